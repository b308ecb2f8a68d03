"""Property-based: random values and shapes thrown at the settings loader give either a valid config or the
one-line ConfigError naming the file and a key, never another exception."""
import dataclasses
import typing

import yaml
from hypothesis import HealthCheck, given, settings, strategies as st

from mock_autopilot.settings import ScenarioFile, SimVehicleSettings
from offboard.config import ConfigError, load_settings
from offboard.settings import ControllerSettings, TrajectorySettings

SCHEMAS = [SimVehicleSettings, ControllerSettings, TrajectorySettings, ScenarioFile]

scalars = st.one_of(
    st.none(), st.booleans(), st.integers(min_value=-10**30, max_value=10**30),
    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8),
    st.sampled_from([0, 1, -1, 0.5, 1e-9, 1e9, 10**400, -10**400, "auxiliary", "torque", "spiral", "x500"]))
values = st.recursive(scalars, lambda inner: st.one_of(st.lists(inner, max_size=7),
                                                       st.dictionaries(st.text(max_size=6), inner, max_size=4)),
                      max_leaves=12)


def keys_of(cls) -> list[str]:
    return [f.name for f in dataclasses.fields(cls)]


def nested_classes(cls) -> dict:
    hints = typing.get_type_hints(cls)
    return {name: tp for name, tp in hints.items() if dataclasses.is_dataclass(tp)}


@st.composite
def documents(draw, cls, depth=0):
    """A mapping that mostly uses the schema's own keys (so validation goes deep), sometimes junk."""
    doc = {}
    nested = nested_classes(cls)
    for key in draw(st.lists(st.sampled_from(keys_of(cls)), max_size=8, unique=True)):
        if key in nested and depth < 2 and draw(st.booleans()):
            doc[key] = draw(documents(nested[key], depth + 1))
        else:
            doc[key] = draw(values)
    if draw(st.integers(0, 9)) == 0:
        doc[draw(st.text(max_size=6))] = draw(values)
    return doc


def check_one(cls, data) -> None:
    try:
        load_settings(cls, data, "fuzz.yaml")
    except ConfigError as exc:
        msg = str(exc)
        assert "\n" not in msg and msg.startswith("fuzz.yaml: "), msg
        assert len(msg.split(": ")) >= 3, msg  # file: key: what is wrong


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True)
@given(st.sampled_from(SCHEMAS).flatmap(lambda cls: st.tuples(st.just(cls), documents(cls))))
def test_loader_never_raises_anything_but_config_error(case):
    cls, data = case
    check_one(cls, data)


@settings(max_examples=200, deadline=None, derandomize=True)
@given(st.sampled_from(SCHEMAS), values)
def test_any_shape_at_top_level(cls, data):
    check_one(cls, data)


def test_shipped_files_survive_a_yaml_roundtrip():
    for path, cls in (("configs/vehicles/x500.yaml", SimVehicleSettings),
                      ("configs/controllers/paper_smc.yaml", ControllerSettings)):
        data = yaml.safe_load(open(path).read())
        assert isinstance(load_settings(cls, data, path), cls)
