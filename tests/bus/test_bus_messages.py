"""The message contract: every message round-trips, the rules hold, the module documents itself."""

from __future__ import annotations

import ast
import io
import math
import tokenize
from pathlib import Path

import msgspec
import numpy as np
import pytest
from bus_helpers import STRATEGIES, command, state, telemetry
from hypothesis import HealthCheck, given, settings

from uvms.bus import messages as M
from uvms.bus.codec import BadMessage, check, decode, encode

MESSAGES_PY = Path(M.__file__)


def test_every_message_type_has_a_strategy():
    assert set(STRATEGIES) == set(M.MESSAGE_TYPES)
    assert len(M.MESSAGE_TYPES) == 12


@pytest.mark.parametrize("msg_type", M.MESSAGE_TYPES, ids=lambda t: t.__name__)
def test_round_trip_every_message_type(msg_type):
    @settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
    @given(STRATEGIES[msg_type])
    def run(msg):
        assert type(msg) is msg_type
        data = encode(msg)
        back = decode(data, msg_type)
        assert type(back) is msg_type
        assert back == msg
        assert encode(back) == data  # canonical: a second trip gives the same bytes
        assert msgspec.msgpack.decode(data)["v"] == 1  # the version travels in every payload

    run()


def test_the_kind_tag_travels_with_the_payload():
    raw = msgspec.msgpack.decode(encode(command()))
    assert raw["msg"] == "command"
    assert list(raw)[:2] == ["msg", "v"]
    assert type(decode(encode(command()))) is M.Command  # no expected type needed


def test_messages_are_frozen_and_keyword_only():
    s = state()
    with pytest.raises(AttributeError):
        s.seq = 3  # type: ignore[misc]
    with pytest.raises(TypeError):
        M.Ops("uvms", 0.0, 0, "arm", "me")  # type: ignore[call-arg]


def test_header_defaults():
    s = state()
    assert s.v == M.PROTOCOL_VERSION == 1
    assert M.Ops(robot="r", t_s=0.0, op="arm", by="me").seq == 0


def test_telemetry_and_truth_carry_the_sample_index_and_old_payloads_still_decode():
    """``sample`` (the plant's State.step) travels in Telemetry and Truth; a payload from a
    publisher that does not send it decodes with 0."""
    tel = telemetry(sample=1234)
    assert decode(encode(tel), M.Telemetry).sample == 1234
    truth = M.Truth(robot="uvms", t_s=1.0, f_true_N=4.0, p_world_tool_m=(0.5, 0.0, 0.1), e_true=(0.0,) * 6,
                    u_thrust_N=(1.0, -1.0), current_world_mps=(0.1, 0.0, 0.0), sample=77)
    assert decode(encode(truth), M.Truth).sample == 77
    for msg, cls in ((tel, M.Telemetry), (truth, M.Truth)):
        raw = msgspec.msgpack.decode(encode(msg))
        del raw["sample"]
        assert decode(msgspec.msgpack.encode(raw), cls).sample == 0
    with pytest.raises(BadMessage, match="sample"):
        raw = msgspec.msgpack.decode(encode(tel))
        raw["sample"] = -1
        decode(msgspec.msgpack.encode(raw), M.Telemetry)


@pytest.mark.parametrize("name", ["uvms", "a", "rov-1", "tank_2", "x" * 64, "0"])
def test_valid_robot_names(name):
    assert M.validate_robot_name(name) == name
    assert state(robot=name).robot == name


@pytest.mark.parametrize("name", ["", "UVMS", "a/b", "a*", "$x", "@v1", "a b", "x" * 65, "é", "a.b"])
def test_invalid_robot_names(name):
    with pytest.raises(ValueError, match="robot"):
        M.validate_robot_name(name)
    with pytest.raises(ValueError, match="robot"):
        state(robot=name)


def test_length_rules_at_construction():
    with pytest.raises(ValueError, match=r"State\.qd_joints_radps: expected 4 numbers to match q_joints_rad"):
        state(qd_joints_radps=(0.0,) * 3)
    with pytest.raises(ValueError, match=r"Command\.tau: expected at least 6 numbers, got 5"):
        command(tau=(0.0,) * 5)
    with pytest.raises(ValueError, match=r"Telemetry\.rho_zeta: expected 10 numbers to match e_zeta"):
        telemetry(rho_zeta=(1.0,) * 9)
    with pytest.raises(ValueError, match=r"Telemetry\.e_zeta: expected at least 1 numbers, got 0"):
        telemetry(n=0)
    with pytest.raises(ValueError, match=r"at most 64"):
        state(n_joints=65)
    # zero joints is a valid (vehicle-only) robot
    assert state(n_joints=0).n_joints == 0
    assert command(n_joints=0).n_joints == 0


def test_validate_lengths_returns_n_and_names_the_field():
    assert M.validate_lengths("X", {"a": (1, 2), "b": (3, 4)}) == 2
    assert M.validate_lengths("X", {"tau": (0,) * 10}, offset={"tau": 6}) == 4
    with pytest.raises(ValueError, match=r"^X\.b: expected 2 numbers to match a \(2 numbers\), got 3$"):
        M.validate_lengths("X", {"a": (1, 2), "b": (1, 2, 3)})


def test_quaternion_must_be_unit():
    assert state(q_world_vehicle=(0.0, 0.0, 0.0, 1.0 + 5e-4)).q_world_vehicle[3] == 1.0005
    with pytest.raises(ValueError, match=r"q_world_vehicle: must be a unit quaternion .* got \|q\| = 0\.5"):
        state(q_world_vehicle=(0.5, 0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="unit quaternion"):
        state(q_world_vehicle=(0.0, 0.0, 0.0, 0.0))


def test_message_rules():
    with pytest.raises(ValueError, match="breach_channel: must name the channel"):
        telemetry(breach=True)
    assert telemetry(breach=True, breach_channel="f", breach_t_s=1.0).breach
    with pytest.raises(ValueError, match="changes: must be empty for op 'get'"):
        M.ParamsRequest(robot="r", t_s=0.0, op="get", changes={"a.b": 1.0})
    with pytest.raises(ValueError, match="must name at least one parameter"):
        M.ParamsRequest(robot="r", t_s=0.0, op="set")
    with pytest.raises(ValueError, match="a refusal must give at least one reason"):
        M.ParamsReply(robot="r", t_s=0.0, accepted=False)
    with pytest.raises(ValueError, match="value_N: must be > 0"):
        M.ForceReference(value_N=0.0)
    with pytest.raises(ValueError, match=r"\|amplitude_N\| must be < value_N"):
        M.ForceReference(type="sine", value_N=1.0, amplitude_N=1.0)
    with pytest.raises(ValueError, match="value_N \\+ step_N must be > 0"):
        M.ForceReference(type="step", value_N=1.0, step_N=-1.0)
    with pytest.raises(ValueError, match="at least 2"):
        M.WaypointsPath(points_m=((0.0, 0.0),))
    with pytest.raises(ValueError, match=r"rpy_rad\[1\]: \|angle\| must be < pi/2"):
        M.OrientationReference(rpy_rad=(0.0, math.pi / 2, 0.0))
    with pytest.raises(ValueError, match="period_s: must be > 0"):
        M.LinePath(period_s=0.0)
    with pytest.raises(ValueError, match="CirclePath.radius_m: must be > 0"):
        M.CirclePath(radius_m=0.0)
    with pytest.raises(ValueError, match="CirclePath.period_s: must be > 0"):
        M.CirclePath(period_s=-2.0)
    bad_ramp = msgspec.msgpack.encode({"msg": "reference", "v": 1, "robot": "r", "t_s": 0.0,
                                       "path": {"type": "circle", "ramp_s": -1.0}})
    with pytest.raises(BadMessage, match="path.ramp_s"):
        decode(bad_ramp, M.Reference)


def test_pilot_and_ops_lease_rules():
    nobody = M.Pilot(robot="r", t_s=1.0, holder="", lease="", ttl_s=0.0)
    assert decode(encode(nobody), M.Pilot) == nobody
    alice = M.Pilot(robot="r", t_s=1.0, holder="alice", lease="L-1", ttl_s=3.0)
    assert decode(encode(alice)).holder == "alice"
    with pytest.raises(ValueError, match="Pilot.lease: holder and lease are both empty"):
        M.Pilot(robot="r", t_s=0.0, holder="alice", lease="", ttl_s=3.0)
    with pytest.raises(ValueError, match="Pilot.lease"):
        M.Pilot(robot="r", t_s=0.0, holder="", lease="L-1", ttl_s=3.0)
    bad = msgspec.msgpack.encode({"msg": "pilot", "v": 1, "robot": "r", "t_s": 0.0, "holder": "a", "lease": "L",
                                  "ttl_s": -1.0})
    with pytest.raises(BadMessage, match="ttl_s"):
        decode(bad, M.Pilot)
    assert M.Ops(robot="r", t_s=0.0, op="arm", by="alice").lease == ""  # bus tools send no lease
    raw = msgspec.msgpack.decode(encode(M.Ops(robot="r", t_s=0.0, op="arm", by="alice", lease="L-1")))
    assert raw["lease"] == "L-1"


def test_path_specs_read_like_the_scenario():
    assert [M.SinePath().type, M.LinePath().type, M.WaypointsPath(points_m=((0, 0), (1, 1))).type,
            M.CirclePath().type] == ["sine", "line", "waypoints", "circle"]
    raw = msgspec.msgpack.decode(encode(M.Reference(robot="r", t_s=0.0, path=M.LinePath())))
    assert raw["path"]["type"] == "line"
    assert raw["force"]["type"] == "constant"


def test_reference_mirrors_the_controllers_scenario_sections():
    """Same field names and defaults as controller/config.py (copied, not imported by bus/)."""
    cfg = pytest.importorskip("uvms.controller.config")
    pairs = [(M.ForceReference, cfg.ForceReferenceConfig), (M.SinePath, cfg.SinePathConfig),
             (M.LinePath, cfg.LinePathConfig), (M.CirclePath, cfg.CirclePathConfig),
             (M.OrientationReference, cfg.OrientationReferenceConfig)]
    for ours, theirs in pairs:
        our_fields = {f.name: f.default for f in msgspec.structs.fields(ours)}
        their_fields = {k: v.default for k, v in theirs.model_fields.items() if k != "type" or ours is M.ForceReference}
        assert our_fields == their_fields, ours.__name__
    assert {f.name for f in msgspec.structs.fields(M.WaypointsPath)} == set(cfg.WaypointsPathConfig.model_fields) - {"type"}


def test_reference_feeds_the_controllers_reference_builder():
    refs = pytest.importorskip("uvms.controller.references")
    msg = M.Reference(robot="r", t_s=0.0, path=M.LinePath(start_m=(0.0, 0.0), end_m=(0.1, 0.0), period_s=10.0),
                      force=M.ForceReference(type="sine", value_N=3.0, amplitude_N=1.0, frequency_radps=1.0))
    at = refs.compile_reference(decode(encode(msg), M.Reference))
    r = at(5.0)
    assert r.f_d_N == pytest.approx(3.0 + math.sin(5.0))
    assert r.p_d_m == pytest.approx([0.1, 0.0])  # the far end of the line at half a period
    circle = M.Reference(robot="r", t_s=0.0, path=M.CirclePath(center_m=(0.01, 0.02), radius_m=0.05, period_s=8.0,
                                                         phase_rad=0.5, clockwise=True, ramp_s=0.0))
    at = refs.compile_reference(decode(encode(circle), M.Reference))
    assert at(2.0).p_d_m == pytest.approx([0.01 + 0.05 * math.cos(0.5 + math.pi / 2),
                                           0.02 + 0.05 * math.sin(0.5 + math.pi / 2)])  # a quarter turn


def test_numpy_helpers():
    a = np.array([1.0, 2.0, 3.0])
    t = M.tup(a)
    assert t == (1.0, 2.0, 3.0) and all(type(x) is float for x in t)
    assert M.tup([1, 2]) == (1.0, 2.0)
    v = M.vec(t)
    assert v.dtype == np.float64 and v.flags.writeable and np.array_equal(v, a)
    # numpy arrays and scalars can go straight into a message's fields
    s = state(nu_body=np.arange(6.0), q_joints_rad=np.zeros(4), qd_joints_radps=np.ones(4), f_meas_N=np.float64(0.25),
              step=np.int64(7))
    back = decode(encode(s), M.State)
    assert back.nu_body == (0.0, 1.0, 2.0, 3.0, 4.0, 5.0) and back.step == 7 and back.f_meas_N == 0.25


def test_check_validates_at_the_sender():
    with pytest.raises(BadMessage, match=r"tau\[3\] is NaN"):
        check(command(tau=(0.0, 0.0, 0.0, float("nan")) + (0.0,) * 6))
    assert check(command()) == command()


# ----------------------------------------------------------------------------------------------
# the module documents itself: a docstring per message, a "#:" comment (unit, frame) per field


def _field_comments() -> dict[str, dict[str, str]]:
    src = MESSAGES_PY.read_text()
    comments: dict[int, str] = {}
    for tok in tokenize.generate_tokens(io.StringIO(src).readline):
        if tok.type == tokenize.COMMENT and tok.string.startswith("#:"):
            comments[tok.start[0]] = tok.string[2:].strip()
    out: dict[str, dict[str, str]] = {}
    for node in ast.parse(src).body:
        if isinstance(node, ast.ClassDef):
            fields = {}
            for item in node.body:
                if isinstance(item, ast.AnnAssign) and isinstance(item.target, ast.Name):
                    line, text = item.lineno - 1, []
                    while line in comments:
                        text.insert(0, comments[line])
                        line -= 1
                    fields[item.target.id] = " ".join(text)
            out[node.name] = fields
    return out


def test_every_message_and_field_is_documented():
    comments = _field_comments()
    documented = set(M.MESSAGE_TYPES) | {M.ForceReference, M.SinePath, M.LinePath, M.WaypointsPath, M.CirclePath,
                                         M.OrientationReference}
    for t in documented:
        assert t.__doc__ and len(t.__doc__) > 20, t.__name__
        for f in msgspec.structs.fields(t):
            owner = next(c.__name__ for c in t.__mro__ if f.name in _field_comments().get(c.__name__, {}))
            assert comments[owner][f.name], f"{t.__name__}.{f.name} has no '#:' comment"


def test_field_comments_name_units():
    comments = _field_comments()
    for cls in ("State", "Command", "Telemetry", "Truth"):
        for name, text in comments[cls].items():
            if name.endswith(("_m", "_N", "_rad", "_radps", "_mps", "_s", "_hz")):
                assert any(u in text for u in (" m", "N", "rad", "s,", "Hz", "m/s")), f"{cls}.{name}: {text}"


def test_choice_constants_match_the_field_types():
    def choices(cls, name):
        f = next(f for f in msgspec.inspect.type_info(cls).fields if f.name == name)
        return set(f.type.values)

    import msgspec.inspect  # noqa: F401

    assert choices(M.Command, "mode") == set(M.COMMAND_MODES)
    assert choices(M.Telemetry, "controller_state") == set(M.CONTROLLER_STATES)
    assert choices(M.Ops, "op") == set(M.OPS)
    assert choices(M.Event, "severity") == set(M.SEVERITIES)
