"""The Python API as a notebook uses it: load, verify, read the results as arrays and as xarray."""

import numpy as np
import pytest

import visreach.api as vr
from visreach.core.errors import UserError

SPEC = """\
visreach: 1
name: toy-api
system:
  states:
    x: {range: [-1, 1], points: 21, unit: m, label: position}
    a: {range: [-1, 1], points: 11}
  controls: {u: {}}
  dynamics:
    x: u
    a: "0"
policy: {type: state-feedback, config: {law: {u: "0.5 * x"}}}
failure: abs(x) >= 0.9
analysis: {type: brt, horizon: 0.5, output_times: [0.25]}
variants:
  calm: {policy: {config: {law: {u: "-0.5 * x"}}}}
"""


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("api")
    (folder / "toy.yaml").write_text(SPEC)
    spec = vr.load(folder / "toy.yaml", set=["system.states.a.points=5"])
    results = vr.verify(spec, folder / "run", workers=1, report=False, log=lambda m: None)
    return folder / "run", {r.variant.name: r for r in results}


def test_read_gives_the_arrays_verify_computed(run):
    folder, results = run
    arrays = vr.read(folder)
    assert list(arrays) == ["nominal", "calm"]
    nominal = arrays["nominal"]
    assert nominal.states == ("x", "a") and nominal.tube.shape == (21, 5) and nominal.tube.dtype == bool
    np.testing.assert_array_equal(nominal.tube, results["nominal"].failing)
    np.testing.assert_allclose(nominal.coords["x"][[0, -1]], [-1, 1])
    assert nominal.control_names == ("u",) and nominal.controls.shape == (21, 5, 1)
    assert list(nominal.snapshots) == [0.25] and nominal.units["x"] == "m"
    # the unstable law fails from more states than the stabilising one
    assert nominal.tube.sum() > arrays["calm"].tube.sum()


def test_to_xarray_names_the_coordinates(run):
    pytest.importorskip("xarray")
    folder, results = run
    ds = vr.to_xarray(folder, "calm")
    assert ds["tube"].dims == ("x", "a") and ds["x"].attrs["units"] == "m"
    assert ds["controls"].dims == ("x_sample", "a_sample", "control")
    assert ds["snapshots"].dims == ("time", "x", "a")
    # selecting by coordinate value gives the array's own element
    i = int(np.argmin(np.abs(ds["x"].values - 0.5)))
    assert bool(ds["tube"].sel(x=0.5, a=0.0, method="nearest")) == bool(results["calm"].failing[i, 2])


def test_reading_what_is_not_a_run_is_a_user_error(tmp_path):
    with pytest.raises(UserError, match="no results.h5 here"):
        vr.read(tmp_path)
    (tmp_path / "results.h5").write_bytes(b"not hdf5")
    with pytest.raises(UserError, match="cannot read it as a visreach results file"):
        vr.read(tmp_path)


def test_results_h5_carries_dimension_scales(run):
    """Every array of a variant has its grid's nodes attached as HDF5 dimension scales, so that h5py
    (and netCDF readers) know each axis's coordinates without knowing the format."""
    import h5py

    folder, _ = run
    with h5py.File(folder / "results.h5") as fh:
        g = fh["calm"]
        for name in ("value", "tube", "target", "snapshots/0"):
            assert [d.label for d in g[name].dims] == ["", ""]
            assert [g[name].dims[i][0].name for i in range(2)] == ["/calm/x", "/calm/a"]
            np.testing.assert_array_equal(g[name].dims[0][0][...], g["grid/x"][...])
        assert [g["controls"].dims[i][0].name for i in range(3)] == ["/calm/x_sample", "/calm/a_sample", "/calm/control"]
        np.testing.assert_array_equal(g["controls"].dims[1][0][...], g["sample_grid/a"][...])
        assert g["controls"].dims[1][0].shape == (5,) and g["grid/a"].shape == (5,)
        assert [s.decode() for s in g["field"].dims[2][0][...]] == ["dx/dt", "da/dt"]
        assert g["grid/x"].attrs["unit"] == "m"  # the old paths still read, through soft links


def test_xarray_opens_a_variant_with_named_coordinates(run):
    xr = pytest.importorskip("xarray")
    pytest.importorskip("h5netcdf")
    folder, results = run
    with xr.open_dataset(folder / "results.h5", engine="h5netcdf", group="calm") as ds:
        assert ds["tube"].dims == ("x", "a") and ds["x"].attrs["unit"] == "m"
        assert ds["controls"].dims == ("x_sample", "a_sample", "control")
        assert list(ds["control"].values) == ["u"]
        np.testing.assert_array_equal(ds["tube"].values, results["calm"].failing)
        i = int(np.argmin(np.abs(ds["x"].values - 0.5)))
        assert bool(ds["tube"].sel(x=0.5, a=0.0, method="nearest")) == bool(results["calm"].failing[i, 2])
