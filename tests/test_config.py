"""`--set key=value` overrides: a value of the wrong kind is a one-line error naming the key, before any run."""

import pytest

from trailnav.config import override
from trailnav.control.pilot import PilotConfig
from trailnav.errors import BadInputError
from trailnav.flight.simflight import FlightConfig
from trailnav.sim.world import WorldConfig


@pytest.mark.parametrize("setting,msg", [
    ("length_m=abc", "length_m='abc': expected a number"),
    ("people=abc", "people='abc': expected a whole number"),
    ("people=1.5", "people=1.5: expected a whole number"),
    ("people=[1]", "expected a whole number"),
    ("turns=abc", "turns='abc': expected a whole number"),  # an optional int: checked against its declared type
    ("tree_density=NaN", "tree_density=nan: expected a finite number"),
    ("fog=maybe", "fog='maybe': expected true or false"),
    ("trail_kind=3", "trail_kind=3: expected a string"),
])
def test_a_value_of_the_wrong_kind_names_the_key(setting, msg):
    with pytest.raises(BadInputError, match=msg.replace("[", r"\[").replace("(", r"\(")):
        override(WorldConfig(), [setting])


def test_values_of_the_right_kind_are_applied_as_that_kind():
    cfg = override(WorldConfig(), ["length_m=100", "people=3", "turns=4", "fog=false", "trail_kind=zigzag"])
    assert (cfg.length_m, cfg.people, cfg.turns, cfg.fog, cfg.trail_kind) == (100.0, 3, 4, False, "zigzag")
    assert isinstance(cfg.length_m, float) and override(cfg, ["turns=null"]).turns is None


@pytest.mark.parametrize("setting,msg", [
    ("tree_density=1e9", "tree_density .* must be between 0 and 5"),
    ("people=-5", "people -5 must be between 0 and 1000"),
    ("hill_amplitude_m=-1", "hill_amplitude_m"),
])
def test_world_ranges(setting, msg):
    with pytest.raises(BadInputError, match=msg):
        override(WorldConfig(), [setting]).validate()


@pytest.mark.parametrize("setting,msg", [
    ("safety.corridor_margin_m=abc", r"safety\.corridor_margin_m='abc': expected a number"),
    ("pilot_hz=0", "pilot_hz must be > 0"),
    ("altitude_m=-5", "--altitude must be between 0.3 and 30 m"),
    ("altitude_m=NaN", "expected a finite number"),
    ("max_time_s=-1", "max_time_s must be > 0"),
])
def test_flight_settings_fail_before_the_flight(setting, msg):
    with pytest.raises(BadInputError, match=msg):
        override(FlightConfig(), [setting]).validate()


def test_a_pilot_configs_own_checks_become_one_line_errors():
    with pytest.raises(BadInputError, match="rate_hz=0.0: rate_hz must be > 0"):
        override(PilotConfig(), ["rate_hz=0"])
    with pytest.raises(BadInputError, match="takeoff_altitude_m must be between 0 and 30 m"):
        override(PilotConfig(), ["takeoff_altitude_m=-5"])
    with pytest.raises(ValueError, match="takeoff_altitude_m"):
        PilotConfig(takeoff_altitude_m=float("nan"))


def test_a_list_setting_takes_any_number_of_values_of_its_type():
    # redtail's exact object-stop rule is one class: tuple[str, ...] is not held to its default's length
    assert override(PilotConfig(), ['object_stop_classes=["person"]']).object_stop_classes == ("person",)
    assert override(PilotConfig(), ["object_stop_classes=[]"]).object_stop_classes == ()
    with pytest.raises(BadInputError, match="expected a string"):
        override(PilotConfig(), ["object_stop_classes=[1]"])
    with pytest.raises(BadInputError, match="expected a list like"):
        override(PilotConfig(), ["object_stop_classes=person"])


def test_an_optional_setting_takes_none_as_python_prints_it():
    assert override(WorldConfig(turns=6), ["turns=None"]).turns is None
    assert override(WorldConfig(turns=6), ["turns=null"]).turns is None
    with pytest.raises(BadInputError, match="expected a string"):  # a non-optional string keeps "None" a string
        override(PilotConfig(), ["control_mode=5"])
    assert override(PilotConfig(), ["control_mode=None"]).control_mode == "None"


def test_null_only_for_a_setting_that_may_be_none_and_a_bare_tuple_takes_any_length():
    from trailnav.flight.simflight import FlightConfig

    with pytest.raises(BadInputError, match=r"safety\.min_clearance_m=null: this setting needs a value"):
        override(FlightConfig(), ["safety.min_clearance_m=null"])  # was a TypeError deep in the checks
    assert override(FlightConfig(max_time_s=30.0), ["max_time_s=null"]).max_time_s is None  # float | None
    assert override(FlightConfig(), ["safety.detour_deg=[30, 60]"]).safety.detour_deg == (30.0, 60.0)
    with pytest.raises(BadInputError, match="expected a number"):
        override(FlightConfig(), ['safety.detour_deg=["a"]'])


def test_infinity_is_spelt_as_python_prints_it_where_a_setting_allows_it():
    # an optional limit (default None) takes inf as "no limit": JSON's spelling and Python's
    assert override(FlightConfig(), ["max_time_s=Infinity"]).max_time_s == float("inf")
    assert override(FlightConfig(), ["max_time_s=inf"]).max_time_s == float("inf")
    with pytest.raises(BadInputError, match="max_time_s must be > 0"):
        override(FlightConfig(), ["max_time_s=-inf"]).validate()
    with pytest.raises(BadInputError, match="expected a finite number"):
        override(FlightConfig(), ["max_time_s=NaN"])
    # a setting whose default is finite still refuses it, whichever the spelling
    for spelling in ("inf", "-inf", "Infinity", "+INF"):
        with pytest.raises(BadInputError, match="expected a finite number"):
            override(WorldConfig(), [f"length_m={spelling}"])


def test_named_numbers_option():
    from trailnav.config import parse_named_numbers

    assert parse_named_numbers(["squeezenet=1e-4", " dog = 0.35"], "--lr", "a=1") == {"squeezenet": 1e-4, "dog": 0.35}
    for bad in (["dog"], ["=0.3"], ["dog=x"]):
        with pytest.raises(BadInputError, match="--lr .*expected NAME=NUMBER, e.g. a=1"):
            parse_named_numbers(bad, "--lr", "a=1")


def test_per_class_stop_thresholds_are_checked_in_the_pilot_config():
    cfg = override(PilotConfig(), ['object_stop_class_min_prob={"dog": 0.35}'])
    assert cfg.object_stop_class_min_prob == {"dog": 0.35}
    for bad in ('{"deer": 0.3}', '{"dog": 1.5}', '{"dog": "x"}'):
        with pytest.raises(BadInputError, match="object_stop_class_min_prob=.*per-class stop threshold"):
            override(PilotConfig(), [f"object_stop_class_min_prob={bad}"])
