"""The TaxiNet system (px, py, theta; steering phi) that the policy tests build policies for."""

from pathlib import Path

from visreach.core.contracts import System


def system(spec_dir, controls=("phi",)) -> System:
    return System(
        states=("px", "py", "theta"),
        controls=controls,
        parameters={"v": 5.0, "L": 5.0},
        dynamics={},
        spec_dir=Path(spec_dir),
        depends_on=("px", "py", "theta"),
    )
