"""The console's HTTP API fuzzed from its own OpenAPI schema (issue 15, item 3), against the real
server (``python -m uvms.server`` under uvicorn, the controller and the plant on a private
loopback bus): schemathesis generates every operation's requests, valid (positive) and invalid
(negative: wrong types, missing fields, out-of-range values, hostile strings), sent as an
anonymous caller, a viewer, an operator without the pilot lease, an operator with it and an admin.

Each caller must get no 5xx answer, ever; and a caller without the right must change nothing: the
parameters, the references, the lease, the users and the alarms read the same before and after an
anonymous caller's or a viewer's run, and the same but the controller's state (an operator may
e-stop at any time) after an operator's run without the lease.

Each state-changing request carries valid command headers (CSRF token, client id, sequence
number, time: ``console_helpers.Client``) so that the fuzzed bodies reach the routes' validation
instead of stopping at the hygiene checks (tests/server/test_server_security.py proves those), and
the commands of a session are paced under its rate limit (20/s) for the same reason: pacing, not a
timing assertion.

Size: ``UVMS_FUZZ_EXAMPLES`` examples per operation and generation mode (default 6: a few minutes
on a 2-core machine). A bigger run::

    UVMS_FUZZ_EXAMPLES=100 .venv/bin/python -m pytest -q -s tests/server/test_server_fuzz.py

prints each caller's figures (operations, requests, answers by status, 5xx) as a JSON line.
"""

from __future__ import annotations

import json
import os
import sys
import time
from collections import Counter
from pathlib import Path

import pytest

# the test extra (pyproject.toml): in CI a missing install fails here instead of skipping
schemathesis = __import__("schemathesis") if os.environ.get("CI") else pytest.importorskip("schemathesis")

import requests  # noqa: E402  (schemathesis's own transport)
from hypothesis import HealthCheck, Phase, given, settings  # noqa: E402
from hypothesis.errors import Unsatisfiable  # noqa: E402
from schemathesis import GenerationMode  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))

from console_helpers import started_system  # noqa: E402

EXAMPLES = int(os.environ.get("UVMS_FUZZ_EXAMPLES", "6"))
#: the commands of one session stay under its rate limit (server.hygiene: 20/s, bursts of 40)
COMMAND_PERIOD_S = 1.0 / 15.0
#: operations that would end the fuzzing caller's own session (not a right: its own door)
OWN_SESSION = {("POST", "/api/logout")}
#: ... and, for a caller that holds the pilot lease, the release of its own lease (the fuzzed
#: parameters, references and ops would then stop at the lease check)
OWN_LEASE = OWN_SESSION | {("POST", "/api/lease/release")}
#: what an operator may do without the pilot lease (docs/security.md): e-stop, ask for the lease,
#: preview, the camera presets, the alarms board, and the simulator's live faults (docs/faults.md
#: "Live faults": the one who injects faults is often not the one who flies)
OPERATOR_WITHOUT_LEASE = {"op estop", "lease request", "reference preview", "fault inject", "faults clear"}


@pytest.fixture(scope="module")
def system(tmp_path_factory):
    with started_system(tmp_path_factory.mktemp("fuzz"), scenario="tank", viser=True, record=False,
                        lease_s=60.0) as s:  # a heartbeat starved on a loaded machine keeps the lease
        # every session is opened first: fuzzed logins and password changes lock the address out of
        # logging in (server.hygiene.LoginThrottle), not the sessions already open
        s.sessions = {name: s.login(name) for name in ("viewer", "op", "op2")}
        s.admin()
        s.anon = s.client()
        yield s


def snapshot(system) -> dict:
    """What a caller without the right must not change, read as the admin (the alarms and the
    controller's state change by themselves: the audit log says who changed them)."""
    a = system.admin()
    out = {}
    for path in ("/api/params", "/api/reference", "/api/users"):
        r = a.get(path)
        assert r.status_code == 200, (path, r.status_code, r.text)
        out[path] = r.json()
    lease = a.get("/api/lease").json()
    out["pilot"] = lease["pilot"] and {k: lease["pilot"][k] for k in ("user", "client", "lease")}
    return out


def accepted_acts(system, mark: int, who: str) -> set[str]:
    """What the audit log says ``who`` ("" for anonymous) did, accepted, after entry ``mark``:
    every state change is audited."""
    return {e["what"] for e in system.audit() if e["id"] > mark and e["who"] == who and e["outcome"] == "accepted"}


def last_id(system) -> int:
    a = system.audit()
    return a[-1]["id"] if a else 0


def fuzz(system, client, name: str, skip: set[tuple[str, str]] = frozenset()) -> dict:
    """Every operation of the schema, ``EXAMPLES`` positive and ``EXAMPLES`` negative cases each,
    sent by ``client`` (None: anonymous); the figures, with every 5xx answer."""
    spec = system.admin().get("/api/openapi.json").json()
    schema = schemathesis.openapi.from_dict(spec)
    session = requests.Session()
    if client is not None:
        session.cookies.set("uvms_session", client.cookies.get("uvms_session"))
    base = system.url
    statuses: Counter = Counter()
    by_op: dict[str, Counter] = {}
    errors: list[dict] = []
    ops = no_negative = 0
    last_command = [0.0]
    t0 = time.monotonic()

    def send(case) -> None:
        method = case.method.upper()
        headers = {"Origin": base}
        if client is not None and method in ("POST", "PUT", "PATCH", "DELETE"):
            wait = last_command[0] + COMMAND_PERIOD_S - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            last_command[0] = time.monotonic()
            headers.update(client.headers_for())
        r = case.call(base_url=base, session=session, headers=headers, timeout=60)
        statuses[r.status_code] += 1
        by_op.setdefault(f"{method} {case.path}", Counter())[r.status_code] += 1
        if r.status_code >= 500:
            errors.append({"method": method, "path": case.formatted_path, "query": case.query,
                           "body": repr(case.body)[:300], "status": r.status_code, "answer": r.text[:300]})

    for result in schema.get_all_operations():
        op = result.ok()
        if (op.method.upper(), op.path) in skip:
            continue
        ops += 1
        for mode in (GenerationMode.POSITIVE, GenerationMode.NEGATIVE):
            @settings(max_examples=EXAMPLES, deadline=None, database=None, derandomize=False,
                      phases=[Phase.explicit, Phase.generate], suppress_health_check=list(HealthCheck))
            @given(op.as_strategy(generation_mode=mode))
            def run(case) -> None:
                send(case)

            try:
                run()
            except Unsatisfiable:  # no negative case: no parameters, or any string is valid
                assert mode is GenerationMode.NEGATIVE, (op.method, op.path)
                no_negative += 1
    figures = {"caller": name, "operations": ops, "without_negative_cases": no_negative,
               "requests": sum(statuses.values()), "statuses": dict(sorted(statuses.items())), "5xx": len(errors),
               "examples_per_mode": EXAMPLES, "elapsed_s": round(time.monotonic() - t0, 1)}
    print(json.dumps(figures), flush=True)
    if os.environ.get("UVMS_FUZZ_VERBOSE"):
        print(json.dumps({k: dict(sorted(v.items())) for k, v in sorted(by_op.items())}), flush=True)
    return {**figures, "errors": errors, "by_operation": by_op}


def assert_no_5xx(fig: dict) -> None:
    assert fig["5xx"] == 0, json.dumps(fig["errors"][:10], indent=1)
    assert fig["requests"] >= fig["operations"] * EXAMPLES  # the run happened


def admin_holds_the_lease(system) -> None:
    system.ensure_lease(system.admin())


def test_anonymous_fuzzing_gets_no_5xx_and_changes_nothing(system):
    admin_holds_the_lease(system)
    before, mark = snapshot(system), last_id(system)
    fig = fuzz(system, None, "anonymous")
    assert_no_5xx(fig)
    assert snapshot(system) == before and accepted_acts(system, mark, "") == set()
    assert not [c for c in fig["statuses"] if c < 400], fig["statuses"]  # nothing served to nobody


def test_viewer_fuzzing_gets_no_5xx_and_changes_nothing(system):
    admin_holds_the_lease(system)
    before, mark = snapshot(system), last_id(system)
    fig = fuzz(system, system.sessions["viewer"], "viewer", skip=OWN_SESSION)
    assert_no_5xx(fig)
    assert snapshot(system) == before and accepted_acts(system, mark, "viewer") == set()


def test_operator_fuzzing_without_the_lease_gets_no_5xx_and_changes_nothing_but_an_estop(system):
    """The admin holds the lease: the operator's parameters, references, takeovers and user
    changes are all refused; only its e-stop (always allowed) may change the controller's state."""
    admin_holds_the_lease(system)
    before, mark = snapshot(system), last_id(system)
    fig = fuzz(system, system.sessions["op"], "operator without the lease", skip=OWN_SESSION)
    assert_no_5xx(fig)
    assert snapshot(system) == before
    acts = accepted_acts(system, mark, "op")
    assert not [a for a in acts if a not in OPERATOR_WITHOUT_LEASE and not a.startswith(("camera", "alarm"))], acts


def test_operator_and_admin_fuzzing_with_the_right_gets_no_5xx(system):
    """With the lease (the operator's, then the admin's) the fuzzed values reach the controller's
    own checks: refusals are 4xx naming the field, never a 5xx."""
    op = system.sessions["op2"]
    r = system.admin().command("POST", "/api/lease/release")  # the admin's, if it held it
    assert r.status_code in (200, 403), r.text
    system.admin().stop_heartbeats()
    system.ensure_lease(op)
    # found by this fuzzing: a key that is no dotted path was refused by the bus contract with
    # an exception the route did not catch (a 500); now a 422 naming the key and the rule
    r = op.command("POST", "/api/params", {"changes": {"not a path": 1.0}})
    assert r.status_code == 422 and "key 'not a path' is not a dotted parameter path" in r.text, r.text
    fig = fuzz(system, op, "operator with the lease", skip=OWN_LEASE)
    assert_no_5xx(fig)
    reached(fig)
    system.ensure_lease(system.admin())  # an admin forces it
    fig = fuzz(system, system.admin(), "admin with the lease", skip=OWN_LEASE)
    assert_no_5xx(fig)
    reached(fig)
    assert set(fig["by_operation"]["POST /api/users"]) - {403, 429}  # the users routes ran


def reached(fig: dict) -> None:
    """The fuzzed parameters, references and ops got past the lease to the routes' validation
    and the controller's own checks (accepted, or refused with their reasons)."""
    for what in ("POST /api/params", "POST /api/reference", "POST /api/ops"):
        codes = fig["by_operation"][what]
        assert codes.get(200, 0) + codes.get(422, 0) > codes.get(403, 0), (what, dict(codes))
