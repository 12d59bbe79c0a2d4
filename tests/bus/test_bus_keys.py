"""Key expressions: the versioned key space, parsing back, other robots rejected."""

import pytest
import zenoh

from uvms.bus import keys as K
from uvms.bus import messages as M


def test_topic_keys():
    assert K.key("uvms", "state") == "uvms/@v1/uvms/state"
    assert [K.key("rov-1", t) for t in K.TOPICS] == [f"uvms/@v1/rov-1/{t}" for t in
                                                       ("state", "command", "telemetry", "truth", "reference", "active_reference",
                                                        "params", "faults", "process_faults", "ops", "pilot", "events")]
    assert K.alive_key("rov-1", "controller") == "uvms/@v1/rov-1/alive/controller"
    assert K.ROLES == ("plant", "rig", "controller", "server")
    for t in K.TOPICS:
        zenoh.KeyExpr(K.key("a", t))  # every key is a valid (canonical) Zenoh key expression


def test_every_topic_has_a_message_type():
    assert set(K.TOPIC_TYPES) == set(K.TOPICS)
    assert set(K.TOPIC_TYPES.values()) | set(K.REPLY_TYPES.values()) == set(M.MESSAGE_TYPES)


@pytest.mark.parametrize("robot", ["", "A", "a/b", "*", "**", "$*", "a b", "@v1", "x" * 65])
def test_bad_robot_names_make_no_key(robot):
    with pytest.raises(K.BadKey, match="robot"):
        K.key(robot, "state")
    with pytest.raises(K.BadKey):
        K.alive_key(robot, "plant")


def test_unknown_topic_and_role():
    with pytest.raises(K.BadKey, match="unknown topic 'status'"):
        K.key("a", "status")
    with pytest.raises(K.BadKey, match="unknown role 'pilot'"):
        K.alive_key("a", "pilot")


def test_parse_key_round_trip_and_rejections():
    for t in K.TOPICS:
        assert K.parse_key(K.key("rov-1", t)) == ("rov-1", t)
        assert K.parse_key(zenoh.KeyExpr(K.key("rov-1", t)), robot="rov-1") == ("rov-1", t)
    with pytest.raises(K.WrongRobot, match="is for robot 'rov-2', not 'rov-1'"):
        K.parse_key("uvms/@v1/rov-2/state", robot="rov-1")
    assert issubclass(K.WrongRobot, K.BadKey) and issubclass(K.BadKey, ValueError)
    for bad in ["uvms/@v1/rov-1", "uvms/@v1/rov-1/status", "uvms/@v1/rov-1/state/x", "other/@v1/rov-1/state",
                "uvms/v1/rov-1/state", "uvms/@v1/Rov/state", "uvms/@v1/rov-1/alive/plant"]:
        with pytest.raises(K.BadKey):
            K.parse_key(bad)
    with pytest.raises(K.BadKey, match="unsupported key space version '@v2'"):
        K.parse_key("uvms/@v2/rov-1/state")


def test_parse_alive_key():
    assert K.parse_alive_key("uvms/@v1/a/alive/plant") == ("a", "plant")
    with pytest.raises(K.WrongRobot):
        K.parse_alive_key("uvms/@v1/b/alive/plant", robot="a")
    with pytest.raises(K.BadKey):
        K.parse_alive_key("uvms/@v1/a/alive/pilot")
    with pytest.raises(K.BadKey):
        K.parse_alive_key("uvms/@v1/a/state")


def test_the_version_chunk_is_verbatim():
    """@v1 is matched only by itself: wildcards of other key spaces never see our keys."""
    ours = zenoh.KeyExpr(K.key("a", "state"))
    assert zenoh.KeyExpr("uvms/@v1/*/state").intersects(ours)
    assert zenoh.KeyExpr(K.robot_pattern("a")).intersects(ours)
    assert zenoh.KeyExpr(K.robot_pattern()).intersects(ours)
    assert not zenoh.KeyExpr("uvms/**").intersects(ours)
    assert not zenoh.KeyExpr("uvms/*/a/state").intersects(ours)
    assert not zenoh.KeyExpr("uvms/@v2/**").intersects(ours)
    assert zenoh.KeyExpr(K.alive_pattern("a")).intersects(K.alive_key("a", "server"))
    assert not zenoh.KeyExpr(K.alive_pattern("a", "plant")).intersects(K.alive_key("a", "server"))
