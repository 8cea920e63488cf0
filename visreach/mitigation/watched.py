"""The variant that runs a monitored variant's watched (inner) policy alone, in the same setting: its tube
says where that policy fails, which the threshold sweep takes its unmonitored field from and `improve
--mode monitor` labels the monitor's data with."""

from __future__ import annotations

from ..core.errors import UserError
from ..core.loader import LoadedSpec, Variant

MONITORED = "monitored"


def _dump(choice) -> tuple:
    return choice.name, choice.config.model_dump(mode="json")


def differences(monitored: Variant, other: Variant) -> list[str] | None:
    """None when `other`'s policy is not `monitored`'s inner one; else what else differs between them
    (sensor, dynamics, system, grids): [] for the watched policy alone."""
    inner = monitored.policy.config.inner
    if _dump(other.policy) != (inner.type, inner.validated.model_dump(mode="json")):
        return None
    return [what for what, same in (
        ("sensor", _dump(other.sensor) == _dump(monitored.sensor)),
        ("dynamics", _dump(other.dynamics) == _dump(monitored.dynamics)),
        ("system", other.system == monitored.system), ("solve grid", other.grid == monitored.grid),
        ("sample grid", other.sample_grid == monitored.sample_grid)) if not same]


def check_monitored(loaded: LoadedSpec, name: str, flag: str, purpose: str) -> Variant:
    v = loaded.variants[name]
    if v.policy.name != MONITORED:
        raise UserError(f"{flag} {name}: its policy is {v.policy.name!r}, not a monitored policy; {purpose}")
    return v


def watched_variant(loaded: LoadedSpec, name: str, flag: str = "--variant", hint: str = "") -> str:
    """The variant that is monitored variant `name`'s inner policy alone. A UserError when none is."""
    v = loaded.variants[name]
    inner = v.policy.config.inner
    why = []
    for other in loaded.variants.values():
        if other.name == name:
            continue
        differs = differences(v, other)
        if differs == []:
            return other.name
        if differs:
            why.append(f"{other.name} has its policy but another {', '.join(differs)}")
    raise UserError(
        f"{flag} {name}: no variant of the spec is its inner policy alone ({inner.type} with the same config, "
        "sensor, dynamics and grids)" + (f": {'; '.join(why)}" if why else "")
        + ". Add one (as `unmonitored` in specs/taxinet-recover.yaml)" + (f"; {hint}" if hint else ""))


def check_watched(loaded: LoadedSpec, name: str, other: str, flag: str) -> None:
    """A UserError unless variant `other` is monitored variant `name`'s inner policy alone."""
    differs = differences(loaded.variants[name], loaded.variants[other])
    if differs is None:
        raise UserError(f"{flag} {other}: its policy is not the policy variant {name!r} watches (its inner one), so "
                        "its tube does not say where that policy fails")
    if differs:
        raise UserError(f"{flag} {other}: it runs the policy variant {name!r} watches, but with another "
                        f"{', '.join(differs)}, so its tube does not say where that policy fails in {name!r}'s setting")
