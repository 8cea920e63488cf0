"""The Python API, for notebooks and scripts: load a spec, verify it, read the results.

    import visreach.api as vr
    spec = vr.load("specs/taxinet-ideal.yaml", set=["system.states.px.points=21"])
    results = vr.verify(spec, "runs/taxinet-ideal")
    tube = results[0].failing            # boolean array over the solve grid

Everything here is what the `visreach` commands do, without the command line.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable, Iterable

from .core.engine import Executor, VariantResult
from .core.engine import verify as _solve
from .core.loader import LoadedSpec, load_spec
from .core.progress import Reporter


def load(spec: str | Path, set: Iterable[str] = ()) -> LoadedSpec:
    """A validated spec with every variant resolved; `set` holds --set style KEY=VALUE overrides."""
    return load_spec(Path(spec), tuple(set))


def verify(spec: LoadedSpec, out: str | Path, workers: int | None = None, variants: list[str] | None = None,
           report: bool = True, log: Callable[[str], None] = print, reporter: Reporter | None = None,
           executor: Executor | None = None) -> list[VariantResult]:
    """Sample, solve, and write results.h5, summary.json, slices/ and (with `report`) report.html."""
    from .report.figures import slice_figures

    out = Path(out)
    results = _solve(spec, out, workers, variants, reporter, log=log, executor=executor)
    slice_figures(spec, results, out / "slices")
    if report:
        from .report.write import write_report

        write_report(spec, results, out, log=log)
    return results
