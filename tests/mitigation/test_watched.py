"""Which variant runs a monitored variant's watched policy alone: one rule for the threshold sweep and
`improve --mode monitor`, read from the shipped recovering-fallback spec and a copy with a night variant."""

import pytest

from visreach.core.errors import UserError
from visreach.core.loader import load_spec
from visreach.mitigation.watched import check_watched, watched_variant

from mitigation_helpers import SPECS

NIGHT = """
  unmonitored-night:
    sensor: {config: {time_of_day: 21.0}}
    policy:
      type: tiny-taxinet
      config: {weights: models/tiny_taxinet.pt, law: {phi: "-0.74 * cte - 0.44 * he", a: "2 * (5 - v)"}}
"""


@pytest.fixture(scope="module")
def recover():
    return load_spec(SPECS / "taxinet-recover.yaml")


def test_each_monitored_variant_of_the_shipped_spec_watches_unmonitored(recover):
    for name in ("nominal", "brake", "slow"):
        assert watched_variant(recover, name) == "unmonitored"
        check_watched(recover, name, "unmonitored", "--labels")
    assert watched_variant(recover, "night") == "night-unmonitored"  # the same policy, the same night sensor


def test_a_variant_with_another_policy_or_another_sensor_is_refused(recover, tmp_path):
    with pytest.raises(UserError, match="is not the policy variant 'nominal' watches"):
        check_watched(recover, "nominal", "ideal", "--labels")
    text = (SPECS / "taxinet-recover.yaml").read_text().replace("weights: models/", f"weights: {SPECS}/models/")
    text = text.replace(f"classifier: models/", f"classifier: {SPECS}/models/")
    spec = tmp_path / "night.yaml"
    spec.write_text(text.rstrip("\n") + "\n" + NIGHT.replace("models/", f"{SPECS}/models/"))
    loaded = load_spec(spec)
    assert watched_variant(loaded, "nominal") == "unmonitored"  # the night copy is not taken for it
    with pytest.raises(UserError, match="with another sensor"):
        check_watched(loaded, "nominal", "unmonitored-night", "--labels")
    # without the morning one, none is found, and the message says why the night one is not it
    no_morning = load_spec(spec, ("variants.unmonitored.sensor.config.time_of_day=12.0",))
    with pytest.raises(UserError, match="unmonitored-night has its policy but another sensor"):
        watched_variant(no_morning, "nominal")
