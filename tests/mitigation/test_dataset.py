"""`visreach dataset`: records labelled by the tube, at grid nodes, resumable, refused across specs."""

import contextlib

import h5py
import numpy as np
import pytest

from visreach.cli.main import main
from visreach.core.errors import UserError
from visreach.core.loader import load_spec
from visreach.mitigation import dataset
from visreach.mitigation.dataset import Options, export, near_boundary, read

from mitigation_helpers import IDEAL_GRID, SPECS, quiet


def test_labels_and_values_are_the_tubes_at_the_exported_nodes(ideal_run, tmp_path):
    loaded, result, out = ideal_run
    path = tmp_path / "d.h5"
    export(loaded, out, path, Options(variants=("nominal",), samples=200, exclude_band=1), log=quiet)
    rec = read(path)
    grid = result.variant.grid
    assert len(rec.label) == 200 and rec.label.sum() == 100  # balanced
    band = near_boundary(result.failing, 1, grid.periodic)
    for state, label, value in zip(rec.states, rec.label, rec.value):
        idx = tuple(int(np.argmin(np.abs(ax.nodes - s))) for ax, s in zip(grid.axes, state))
        node = np.array([ax.nodes[i] for ax, i in zip(grid.axes, idx)])
        assert np.allclose(node, state)  # a grid node, not an interpolated point
        assert bool(result.failing[idx]) == label
        assert np.isclose(result.solution.value[idx], value, rtol=1e-5, atol=1e-6)
        assert not band[idx]  # excluded: within one cell of the boundary
    # the state sensor's observation is the state itself
    assert np.allclose(rec.observations, rec.states)
    # the states alone (what a leakage check reads), per split, are the records' own
    for split in (None, 0, 1):
        states, names = dataset.read_states(path, split)
        np.testing.assert_array_equal(states, read(path, split).states)
        assert names == rec.names


def test_stratified_keeps_the_grids_proportion(ideal_run, tmp_path):
    loaded, result, out = ideal_run
    path = tmp_path / "s.h5"
    export(loaded, out, path, Options(variants=("nominal",), samples=400, sampling="stratified"), log=quiet)
    frac = read(path).label.mean()
    assert abs(frac - result.failing.mean()) < 0.01


def test_an_interrupted_export_resumes_to_the_same_file(ideal_run, tmp_path):
    loaded, _, out = ideal_run
    opts = Options(variants=("nominal",), samples=300, batch=64)
    whole = tmp_path / "whole.h5"
    export(loaded, out, whole, opts, log=quiet)
    part = tmp_path / "part.h5"

    class Interrupting:  # a Reporter whose progress hook stops the export after two batches
        @contextlib.contextmanager
        def task(self, description, total, unit, completed=0):
            done = [completed]

            def advance(n):
                done[0] += n
                if done[0] >= 128:
                    raise KeyboardInterrupt

            yield advance

    with pytest.raises(KeyboardInterrupt):
        export(loaded, out, part, opts, log=quiet, reporter=Interrupting())
    with pytest.raises(UserError, match="unfinished"):
        read(part)
    logs = []
    export(loaded, out, part, opts, log=logs.append)
    assert any("resuming at record 128" in m for m in logs)
    a, b = read(whole), read(part)
    for field in ("observations", "states", "label", "value", "split"):
        assert np.array_equal(getattr(a, field), getattr(b, field)), field


def test_other_options_or_another_spec_are_refused(ideal_run, tmp_path):
    loaded, _, out = ideal_run
    path = tmp_path / "d.h5"
    export(loaded, out, path, Options(variants=("nominal",), samples=100), log=quiet)
    with pytest.raises(UserError, match="other options"):
        export(loaded, out, path, Options(variants=("nominal",), samples=120), log=quiet)
    other = load_spec(SPECS / "taxinet.yaml", IDEAL_GRID)
    with pytest.raises(UserError, match="another spec|other states, sensor"):
        dataset.check_matches(read(path), other.base, path)


def test_the_command_reports_counts_and_bad_options(ideal_run, tmp_path, capsys):
    _, _, out = ideal_run
    path = tmp_path / "cli.h5"
    argv = ["dataset", str(SPECS / "taxinet-ideal.yaml"), "--run", str(out), "--out", str(path), "--samples", "50",
            *sum((["--set", s] for s in IDEAL_GRID), [])]
    main(argv)
    assert "dataset: 50 records (25 failing, 25 safe" in capsys.readouterr().out
    with h5py.File(path) as fh:
        assert fh["observations"].fletcher32 and fh.attrs["done"] == 50
    with pytest.raises(SystemExit) as exc:
        main(argv[:-6] + ["--variant", "nope", "--out", str(tmp_path / "x.h5")] + argv[-6:])
    assert exc.value.code == 1
    assert "--variant: nope" in capsys.readouterr().err


def test_camera_records_hold_the_rendered_images(camera_run):
    _, _, _, data = camera_run
    rec = read(data)
    assert rec.observations.shape == (160, 128, 256, 3) and rec.observations.dtype == np.uint8
    assert rec.observations.std() > 5  # real pictures, not blanks


def test_the_torch_dataset_reads_one_split(ideal_run, tmp_path):
    import torch

    from visreach.mitigation.torch_data import BRTDataset

    loaded, _, out = ideal_run
    path = tmp_path / "t.h5"
    export(loaded, out, path, Options(variants=("nominal",), samples=100), log=quiet)
    train, held = BRTDataset(path, split=0), BRTDataset(path, split=1)
    assert len(train) + len(held) == 100 and len(held) > 0
    obs, label, state = next(iter(torch.utils.data.DataLoader(train, batch_size=8)))
    assert obs.shape == (8, 3) and label.dtype == torch.bool and torch.allclose(obs, state)
