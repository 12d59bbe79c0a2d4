"""docs/bus.md carries the generated message reference, up to date with bus/messages.py."""

from pathlib import Path

from uvms.bus.docgen import BEGIN, END, message_reference

DOC = Path(__file__).resolve().parents[2] / "docs" / "bus.md"


def test_docs_message_reference_is_up_to_date():
    text = DOC.read_text()
    assert BEGIN in text and END in text
    section = text[text.index(BEGIN): text.index(END) + len(END)]
    assert section == message_reference(), "docs/bus.md is stale: run `python -m uvms.bus.docgen` and paste"


def test_reference_covers_every_message_and_field():
    import msgspec

    from uvms.bus import messages as M

    ref = message_reference()
    for t in M.MESSAGE_TYPES:
        assert f"### {t.__name__} (message)" in ref
        for f in msgspec.structs.fields(t):
            assert f"| `{f.name}` |" in ref
    assert "| `f_meas_N` | float | required | Measured normal contact force, N" in ref


def test_docs_name_every_key_and_flag():
    text = DOC.read_text()
    from uvms.bus.keys import TOPICS

    for t in TOPICS:
        assert f"`uvms/@v1/<robot>/{t}`" in text
    for flag in ("--connect", "--listen", "--zenoh-config", "--robot", "--bus-mode"):
        assert flag in text
