"""The bridge's message decoders: valid messages round-trip, everything else is refused with a reason."""

from __future__ import annotations

import msgspec
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from handloop.executive.bridge import messages as m
from handloop.executive.bridge.client import status_of
from handloop.executive.robot import NO_COMMAND, Action, RobotStatus

ALL = [cls for cls in m.MAX_BYTES if cls.__module__ == m.__name__]  # not the kinds other protocols register


def _status(command: str = "c-1", phase: str = "running") -> m.CommandStatus:
    return m.CommandStatus(command=command, phase=phase)


EXAMPLES: dict[type, m.Message] = {
    m.Heartbeat: m.Heartbeat(version=1, executive="e1", seq=3, period_ms=50.0),
    m.State: m.State(version=1, seq=1, stamp=0.5, sent_ns=1, q=[0.0] * 7, dq=[0.0] * 7, gripper_width=0.08,
                     arm=_status(), gripper=_status("", "idle"), executive_ok=True),
    m.TrajectoryChunk: m.TrajectoryChunk(version=1, command="c-2", name="pickup", index=0, count=1, t=[0.0, 0.001],
                                         q=[[0.0] * 7] * 2, dq=[[0.0] * 7] * 2, ddq=[[0.0] * 7] * 2),
    m.GripperMove: m.GripperMove(version=1, command="c-3", width=0.08, speed=0.1),
    m.GripperGrasp: m.GripperGrasp(version=1, command="c-4", width=0.04, force=40.0, epsilon=0.01),
    m.Stop: m.Stop(version=1, command="c-5"),
    m.Ping: m.Ping(version=1, command="c-6", sent_ns=12),
    m.Reply: m.Reply(version=1, command="c-6", accepted=False, reason="no", stamp=1.0),
    m.CameraImage: m.CameraImage(version=1, camera="scene", seq=1, stamp=0.1, width=2, height=1, data=bytes(6)),
    m.CameraInfo: m.CameraInfo(version=1, camera="scene", width=640, height=480, K=[500.0, 0, 319.5, 0, 500, 239.5, 0, 0, 1],
                               T_world=[1.0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]),
    m.Truth: m.Truth(version=1, stamp=0.0, containers={"source": [1.0] + [0.0] * 15}, lid_angles={}, blocks={},
                     finger_contacts={"block_1": 2}),
    m.JudgeRequest: m.JudgeRequest(version=1, command="c-7", steps=[m.StepSpan(name="approach", t_start=0.0, t_end=1.0)]),
    m.Verdict: m.Verdict(version=1, task="crate_to_crate", success=True),
    m.ServoTarget: m.ServoTarget(version=1, command="c-8", seq=1, T=[1.0, 0, 0, 0.5, 0, 1, 0, 0, 0, 0, 1, 0.3, 0, 0, 0, 1]),
    m.TeleopTarget: m.TeleopTarget(version=1, seq=1, t=0.1, T=[1.0, 0, 0, 0.5, 0, 1, 0, 0, 0, 0, 1, 0.3, 0, 0, 0, 1]),
    m.TeleopEvent: m.TeleopEvent(version=1, seq=2, t=0.2, button="grasp", width=0.04, force=20.0),
    m.TeleopStatus: m.TeleopStatus(version=1, phase="recording", samples=10),
    m.LibraryIndex: m.LibraryIndex(version=1, library="cell1", skills=[m.SkillEntry(
        id=1, task_kind="crate_to_crate", source_kind="crate", sink_kind="crate", object="block_1", variant="segmented",
        steps=["approach"], sha256="0" * 64, size=10)]),
    m.SkillBlob: m.SkillBlob(version=1, id=1, sha256="0" * 64, skill=b"{}"),
}


def _dict(cls: type) -> dict:
    """The example of ``cls`` as plain MessagePack-able values (bytes stay bytes)."""
    return msgspec.to_builtins(EXAMPLES[cls], builtin_types=(bytes,))


def test_every_kind_has_an_example():
    assert set(EXAMPLES) == set(ALL)


@pytest.mark.parametrize("cls", ALL, ids=lambda c: c.__name__)
def test_valid_messages_round_trip(cls):
    msg = EXAMPLES[cls]
    assert m.decode(cls, m.encode(msg)) == msg


@pytest.mark.parametrize("cls", ALL, ids=lambda c: c.__name__)
def test_unknown_version_is_refused_by_name(cls):
    d = _dict(cls)
    d["version"] = 2
    with pytest.raises(m.MessageError, match=r"protocol version 2 is not supported .* `\$.version`"):
        m.decode(cls, msgspec.msgpack.encode(d))


@pytest.mark.parametrize("cls", ALL, ids=lambda c: c.__name__)
def test_missing_and_unknown_fields_are_named(cls):
    d = _dict(cls)
    d["surplus"] = 1
    with pytest.raises(m.MessageError, match="unknown field `surplus`"):
        m.decode(cls, msgspec.msgpack.encode(d))
    d.pop("surplus")
    d.pop("version")
    with pytest.raises(m.MessageError, match="missing required field `version`"):
        m.decode(cls, msgspec.msgpack.encode(d))


@pytest.mark.parametrize("cls", ALL, ids=lambda c: c.__name__)
def test_oversized_payloads_are_refused_before_parsing(cls):
    with pytest.raises(m.MessageError, match=f"more than the {m.MAX_BYTES[cls]}"):
        m.decode(cls, b"\x00" * (m.MAX_BYTES[cls] + 1))


@pytest.mark.parametrize("value, field", [
    (float("nan"), r"\$.q\[3\]"), (float("inf"), r"\$.q\[3\]"), (12.0, r"\$.q\[3\]"),
])
def test_state_joint_values_must_be_finite_and_bounded(value, field):
    d = _dict(m.State)
    d["q"][3] = value
    with pytest.raises(m.MessageError, match=field):
        m.decode(m.State, msgspec.msgpack.encode(d))


def test_state_with_six_joints_names_the_field():
    d = _dict(m.State)
    d["q"] = [0.0] * 6
    with pytest.raises(m.MessageError, match=r"state: .*length >= 7 - at `\$.q`"):
        m.decode(m.State, msgspec.msgpack.encode(d))


def test_trajectory_chunk_cross_field_checks():
    d = _dict(m.TrajectoryChunk)
    d["t"] = [0.0, 0.0]
    with pytest.raises(m.MessageError, match=r"increase strictly.*`\$.t\[1\]`"):
        m.decode(m.TrajectoryChunk, msgspec.msgpack.encode(d))
    d["t"] = [0.0, 0.001, 0.002]
    with pytest.raises(m.MessageError, match=r"2 samples but 3 times - at `\$.q`"):
        m.decode(m.TrajectoryChunk, msgspec.msgpack.encode(d))
    d["t"], d["index"], d["count"] = [0.0, 0.001], 1, 1
    with pytest.raises(m.MessageError, match=r"index 1 must be below count 1"):
        m.decode(m.TrajectoryChunk, msgspec.msgpack.encode(d))


def test_image_size_must_match_its_data():
    d = _dict(m.CameraImage)
    d["data"] = bytes(5)
    with pytest.raises(m.MessageError, match=r"5 bytes for a 2x1 rgb8 image \(needs 6\)"):
        m.decode(m.CameraImage, msgspec.msgpack.encode(d))


# --- property-based: nothing crashes a decoder -------------------------------------------------------
_scalars = st.none() | st.booleans() | st.integers(-(2**63), 2**64 - 1) | st.floats(allow_nan=True) | st.text(max_size=40) | st.binary(max_size=40)
_values = st.recursive(_scalars, lambda inner: st.lists(inner, max_size=8) | st.dictionaries(st.text(max_size=12), inner, max_size=8), max_leaves=40)


def _decodes_or_refuses(cls, payload: bytes) -> None:
    try:
        msg = m.decode(cls, payload)
    except m.MessageError as e:
        assert str(e).startswith(m.KIND[cls] + ":") and len(str(e)) > len(m.KIND[cls]) + 2
    else:
        assert isinstance(msg, cls) and msg.version == m.VERSION


@pytest.mark.parametrize("cls", ALL, ids=lambda c: c.__name__)
@settings(max_examples=50, deadline=None)
@given(payload=st.binary(max_size=400))
def test_random_bytes_are_refused_with_a_reason(cls, payload):
    _decodes_or_refuses(cls, payload)


@pytest.mark.parametrize("cls", ALL, ids=lambda c: c.__name__)
@settings(max_examples=50, deadline=None)
@given(value=_values)
def test_random_msgpack_structures_are_refused_with_a_reason(cls, value):
    _decodes_or_refuses(cls, msgspec.msgpack.encode(value))


@pytest.mark.parametrize("cls", ALL, ids=lambda c: c.__name__)
@settings(max_examples=50, deadline=None)
@given(data=st.data())
def test_valid_messages_with_one_field_replaced_are_refused_or_valid(cls, data):
    d = _dict(cls)
    key = data.draw(st.sampled_from(sorted(d)))
    d[key] = data.draw(_values)
    _decodes_or_refuses(cls, msgspec.msgpack.encode(d))


# --- command ids: a status about another command never completes this one ------------------------------
def test_stale_success_of_a_previous_command_is_not_this_commands_state():
    state, command, _ = status_of(_status("e-1", "succeeded"), 1, 2, None)
    assert RobotStatus(arm=state, arm_command=command).of(2) is None
    assert status_of(_status("e-2", "succeeded"), 2, 2, None) == (Action.SUCCEEDED, 2, "")
    assert status_of(_status("other-9", "succeeded"), NO_COMMAND, 2, None) == (Action.IDLE, NO_COMMAND, "")


def test_a_lost_robot_fails_the_command_in_flight():
    state, command, why = status_of(_status("e-2", "running"), 2, 2, "robot lost: token went")
    assert (state, command) == (Action.FAILED, 2) and why.startswith("robot lost")
    assert status_of(_status("e-1", "succeeded"), 1, 2, "robot lost: x")[:2] == (Action.FAILED, 2)  # 2 never taken up
    assert status_of(_status("e-2", "succeeded"), 2, 2, "robot lost: x")[0] is Action.SUCCEEDED  # it ended before


@pytest.mark.parametrize("cls", [m.ServoTarget, m.TeleopTarget])
def test_hand_and_servo_targets_must_be_rigid_transforms(cls):
    bad = _dict(cls)
    bad["T"] = [2.0, 0, 0, 0.5, 0, 1, 0, 0, 0, 0, 1, 0.3, 0, 0, 0, 1]  # a stretch, not a rotation
    with pytest.raises(m.MessageError, match=r"not a rigid transform .* at `\$\.T`"):
        m.decode(cls, msgspec.msgpack.encode(bad))


def test_a_teleop_mark_must_name_its_rule_and_buttons_are_a_closed_set():
    with pytest.raises(m.MessageError, match=r"names the rule .* at `\$\.step`"):
        m.decode(m.TeleopEvent, msgspec.msgpack.encode({"version": 1, "seq": 1, "t": 0.0, "button": "mark"}))
    with pytest.raises(m.MessageError, match=r"teleop button: .*\$\.button"):
        m.decode(m.TeleopEvent, msgspec.msgpack.encode({"version": 1, "seq": 1, "t": 0.0, "button": "explode"}))
