"""core/memo.py: a packed value is built once per object, never handed to another object."""

from dataclasses import dataclass

from uvms.core.memo import IdentityMemo


@dataclass(frozen=True)
class _P:
    value: float


def test_a_value_is_built_once_per_object_and_equal_objects_keep_their_own():
    memo, built = IdentityMemo(), []

    def build(p):
        built.append(p)
        return [p.value]

    a, b = _P(1.0), _P(1.0)  # equal, not the same object
    va = memo(a, build)
    assert memo(a, build) is va and len(built) == 1
    vb = memo(b, build)
    assert vb is not va and vb == va and len(built) == 2


def test_an_entry_keeps_its_object_alive_and_the_memo_is_bounded():
    memo = IdentityMemo(size=4)
    objs = [_P(float(i)) for i in range(10)]
    for o in objs:
        assert memo(o, lambda p: p.value) == o.value
    assert len(memo._entries) <= 4
    # an id is only reused once its object is gone, and an entry holds its object: a new object can
    # never be handed an old one's value
    for _ in range(50):
        assert memo(_P(7.5), lambda p: p.value) == 7.5
