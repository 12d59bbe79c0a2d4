"""The controller on the bus (``uvms controller``): the same ``Law`` as the offline loop.

State, reference and ops in; command and telemetry out; a ``params`` queryable (get, or set
with accept/reject and the reasons). Every State is answered by one Command for the same step
(lockstep-ready). The supervisor (``controller.supervisor``) decides whether the law's effort is
sent: disarmed and e-stopped commands carry zero effort. A state that stops arriving stops the
commands (the plant's watchdog takes over) and raises an event.

The pilot stream (``Pilot`` on ``pilot``, from the console server): an ``arm`` sent under a lease
binds the armed state to it (``controller.supervisor.on_pilot``); the rule is checked when a Pilot
arrives, at every state and by the watchdog thread, so a stream that stops or says nobody disarms
the controller at once (event kind "pilot", severity "alarm"). ``pilot_timeout_s`` (default 1 s, or
the environment variable ``UVMS_PILOT_TIMEOUT_S``) is how old the last Pilot may be.

Recovery (docs/method.md, "Recovery"): an ``arm`` that finds no usable contact (the filtered force
not strictly inside the contact window of ``controller.approach.contact_window``, or the law's
initialisation infeasible on the force channel) starts the guarded approach
(``controller.approach``) instead: Commands carry mode "approach" (armed) and Telemetry
``controller_state`` "approach" while it runs; at contact the law is re-initialised at that sample
and the controller is armed; a failed approach (a guard) disarms with an alarm. Each transition is
an Event of kind "recovery". Its settings: ``approach`` (an ``ApproachParams``), else the
scenario's ``[controller.approach]``, whose speed the environment variable
``UVMS_APPROACH_SPEED_MPS`` overrides; the band is always taken from ``[performance]``. The op
``approach`` ("return to panel") starts the same approach whatever the contact.

Hold (``controller.hold``): the op ``hold`` keeps the vehicle's pose and the joints where they are,
armed, with no contact task: Commands carry mode "hold", Telemetry ``controller_state`` "hold"
(its errors against the reference, the law's start window as the envelope). The law does not run
meanwhile; ``arm`` re-initialises it (or approaches first when there is no contact).
"""

from __future__ import annotations

import math
import os
import queue
import threading
import time
from dataclasses import dataclass, replace
from typing import Callable

import msgspec
import numpy as np

from uvms.bus.codec import BadMessage
from uvms.bus.messages import (
    Command,
    Ops,
    ParamsReply,
    ParamsRequest,
    Pilot,
    Reference,
    State,
    Telemetry,
    tup,
)
from uvms.bus.node import ReportingNode
from uvms.bus.session import BusConfig

from .approach import ApproachParams, approach_init, approach_params, approach_step, contact_problem
from .hold import HoldTelemetry, hold_init, hold_params, hold_step
from .config import ApproachConfig, ControllerSettings, ReferenceConfig
from .kinematics import quat_to_rot, tool_pose
from .law import Law
from .params import apply_changes, check_live_change, envelope_check, flatten, force_band_check
from .ppc import CHANNELS, ControllerInput
from .references import compile_reference, force_function
from .supervisor import (
    PilotSeen,
    Supervisor,
    apply_op,
    effort_allowed,
    on_approach_outcome,
    on_law_breach,
    on_pilot,
    reinitialised,
)
from .transforms import orientation_error

#: The default age limit of the last Pilot message for a controller armed under a lease, s.
DEFAULT_PILOT_TIMEOUT_S = 1.0
#: The environment variable that sets it when the constructor is not told (``uvms controller``).
PILOT_TIMEOUT_ENV = "UVMS_PILOT_TIMEOUT_S"


def pilot_timeout_from_env(environ=None) -> float:
    """The pilot timeout, s: ``UVMS_PILOT_TIMEOUT_S`` if set (a number > 0), else 1 s."""
    text = (os.environ if environ is None else environ).get(PILOT_TIMEOUT_ENV, "").strip()
    if not text:
        return DEFAULT_PILOT_TIMEOUT_S
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"{PILOT_TIMEOUT_ENV}: expected a number of seconds > 0, got {text!r}") from None
    return _check_pilot_timeout(value, PILOT_TIMEOUT_ENV)


#: The environment variable that sets the approach speed (m/s) when the constructor is not told.
APPROACH_SPEED_ENV = "UVMS_APPROACH_SPEED_MPS"


def approach_from_env(environ=None, cfg=None) -> ApproachParams:
    """The approach's parameters: the scenario's ``[controller.approach]`` (``cfg``; None: every
    key at its default), with ``UVMS_APPROACH_SPEED_MPS`` (m/s, > 0) as the speed if set."""
    cfg = ApproachConfig() if cfg is None else cfg
    text = (os.environ if environ is None else environ).get(APPROACH_SPEED_ENV, "").strip()
    if not text:
        return approach_params(cfg)
    try:
        return approach_params(cfg, speed_mps=float(text))
    except ValueError as exc:
        raise ValueError(f"{APPROACH_SPEED_ENV}: expected a speed in m/s > 0, got {text!r} ({exc})") from None


def _check_pilot_timeout(value: float, what: str) -> float:
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{what}: must be a finite number of seconds > 0, got {value!r}")
    return float(value)


#: s after an answer within which the same State again is a repeat (the plant resends every
#: sim/node.py RESEND_S while waiting; a restarted plant's first State comes much later)
REPEAT_S = 10.0


@dataclass
class ControllerNodeStats:
    states: int = 0
    commands: int = 0
    telemetry: int = 0
    repeats: int = 0  #: States the plant sent again, answered with the Command already sent
    events: list = None  # type: ignore[assignment]

    def __post_init__(self):
        self.events = []


def _shifted(ref_fn: Callable, start_t_s: float) -> Callable:
    """A reference evaluated at t - start (held at its t = 0 value before the start)."""
    return lambda t: ref_fn(max(0.0, t - start_t_s))


def reference_from_message(msg: Reference) -> tuple[ReferenceConfig, Callable]:
    """A bus Reference as the scenario's reference section and its function of the controller's
    time t (evaluated at t - start_t_s). Raises ValueError (pydantic's) when the controller's model
    refuses it."""
    cfg = ReferenceConfig.model_validate(
        _tupled(msgspec.to_builtins({"force": msg.force, "path": msg.path, "orientation": msg.orientation})))
    return cfg, _shifted(compile_reference(cfg), msg.start_t_s)


class ControllerNode:
    """One controller process: bus membership, the law, the supervisor, live parameters."""

    def __init__(self, settings: ControllerSettings, build: Callable[[ControllerSettings], Law],
                 bus: BusConfig, *, arm: bool = False, telemetry_every: int = 10,
                 stale_after_s: float = 0.1, pilot_timeout_s: float | None = None,
                 approach: ApproachParams | None = None):
        self.settings = settings
        self.build = build
        self.law = build(settings)
        self.ref_fn = compile_reference(settings.reference)
        self.telemetry_every = max(1, int(telemetry_every))
        self.stale_after_s = stale_after_s
        self.pilot_timeout_s = (pilot_timeout_from_env() if pilot_timeout_s is None
                                else _check_pilot_timeout(pilot_timeout_s, "pilot_timeout_s"))
        self._pilot: PilotSeen | None = None
        self._approach_given = approach is not None  # else it follows [controller.approach], live too
        self.approach_params = (approach_from_env(cfg=settings.controller.approach) if approach is None
                                else approach)
        self._ast = None  # the approach's state while approaching (controller.approach)
        self._hst = None  # the hold's state while holding (controller.hold)
        self.sup = Supervisor("armed", "armed at start") if arm else Supervisor()
        self.stats = ControllerNodeStats()
        self._lock = threading.RLock()  # law, settings, reference, supervisor
        self._cst = None
        self._posture_rad: tuple[float, ...] | None = None  # the law's first nominal posture (_approach)
        self._t0 = None
        self._last_inp: ControllerInput | None = None
        self._last_e: np.ndarray | None = None
        self._last_state_wall = None
        self._stale = False
        self._rate_hz = 0.0
        self._inbox: queue.Queue = queue.Queue(maxsize=1)
        # (State, its Command, wall s): a plant sends an unanswered State again (sim/node.py
        # RESEND_S); the repeat gets the same Command, the law does not step twice on one sample
        self._answered: tuple[State, Command, float] | None = None
        self._stop = threading.Event()
        # events, bad-message and liveliness reports: the node base's (bus/node.py)
        self.node = ReportingNode(bus, source="controller", log=self.stats.events)
        n = self.node
        self.pub_cmd = n.publisher("command", express=True)
        self.pub_tel = n.publisher("telemetry")
        # the reference it accepted, for every observer (the plant's truth, the console)
        self.pub_active_ref = n.publisher("active_reference")
        n.subscribe("state", self._on_state)
        n.subscribe("ops", self._on_ops)
        n.subscribe("pilot", self._on_pilot)
        n.subscribe("reference", self._on_reference, inline=False)  # validation and checks take ms
        n.queryable("params", self._on_params)
        n.declare_alive("controller")
        n.report_alive("*", ignore=("controller",))
        self._worker = threading.Thread(target=self._work, name="controller-law", daemon=True)
        self._watchdog = threading.Thread(target=self._watch, name="controller-watchdog",
                                          daemon=True)

    # -- lifecycle --------------------------------------------------------------------------------

    def warm_up(self) -> None:
        """Run the law once on a made-up input so that its compiled kernels are loaded before the
        first real state (a first step paying the load would stall a real-time plant)."""
        n = self.law.params.kin.n_joints
        inp = ControllerInput(0.0, np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(6),
                              np.zeros(n), np.zeros(n), 1.0)
        try:
            ref = self.ref_fn(0.0)
            st = self.law.init(inp, ref)
            self.law.step(st, inp, ref)
            if self.law.mode in ("paper", "hardened"):  # and the approach's kernels (recovery)
                A = self._approach()
                approach_step(self.law.params, A, approach_init(self.law.params, A, inp), inp, ref)
                hold_step(self.law.params, hold_params(A), hold_init(self.law.params, inp), inp)
        except Exception:  # warm-up only: the real first step will report any problem
            pass

    def start(self) -> None:
        self.warm_up()
        self._worker.start()
        self._watchdog.start()

    def stop(self) -> None:
        self._stop.set()

    def close(self) -> None:
        self.stop()
        if self._worker.is_alive():
            self._worker.join(timeout=2.0)
        if self._watchdog.is_alive():
            self._watchdog.join(timeout=2.0)
        self.node.close()

    @property
    def pilot(self) -> PilotSeen | None:
        """The last Pilot message received (holder, lease, arrival on the monotonic clock), if any."""
        return self._pilot

    def event(self, kind: str, severity: str, text: str, t_s: float = 0.0) -> None:
        """An event from the controller at ``t_s`` (its state's time; never raises)."""
        self.node.event(kind, severity, text, t_s)

    # -- inputs (Zenoh's threads: hand over, never block) ---------------------------------------

    def _on_state(self, msg: State) -> None:
        n = self.law.params.kin.n_joints
        if len(msg.q_joints_rad) != n:  # refused as a bad message (counted, reported 1st, 10th, ...)
            raise BadMessage(f"q_joints_rad: expected {n} joint angles (this robot's joints), got "
                             f"{len(msg.q_joints_rad)}", "q_joints_rad")
        try:
            self._inbox.put_nowait(msg)
        except queue.Full:  # keep the newest state: drop the one not yet processed
            try:
                self._inbox.get_nowait()
            except queue.Empty:
                pass
            self._inbox.put_nowait(msg)

    def _approach(self) -> ApproachParams:
        """The approach's parameters with the design's band from ``[performance]`` and, for its
        posture task, the law's nominal posture: the one of its first initialisation in this
        process (None before: the approach's start)."""
        perf = self.settings.performance
        posture = self.approach_params.posture_rad
        if posture is None:
            posture = self._posture_rad
        return replace(self.approach_params, force_min_N=perf.force_min_N, force_max_N=perf.force_max_N,
                       posture_rad=posture)

    def _contact_problem(self) -> str | None:
        """Why the law cannot start from the last measurement (None: it can, or nothing measured
        yet: the freshness rule refuses then). Called with the lock held."""
        inp = self._last_inp
        if inp is None or self.law.mode not in ("paper", "hardened"):
            return None
        ref = self.ref_fn(inp.t_s)
        f = getattr(self._cst, "f_filt_N", None) if self._cst is not None else None
        f = inp.f_meas_N if f is None or not math.isfinite(f) else f
        problem = contact_problem(self.law.params, self._approach(), float(f), float(ref.f_d_N))
        if problem is not None:
            return problem
        trial = getattr(self.law.init(inp, ref), "breach", None)
        if trial is not None and trial.channel == "f":
            return f"the law's initialisation is infeasible on f (xi = {trial.value:.3g})"
        return None

    def _on_ops(self, ops: Ops) -> None:
        with self._lock:
            breached = self._cst is not None and getattr(self._cst, "breach", None) is not None
            fresh = self._last_state_wall is not None and not self._stale
            no_contact = self._contact_problem() if ops.op == "arm" and self.sup.state != "estop" else None
            d = apply_op(self.sup, ops.op, state_fresh=fresh, law_breached=bool(breached), lease=ops.lease,
                         pilot=self._pilot, now_s=time.monotonic(), pilot_timeout_s=self.pilot_timeout_s,
                         no_contact=no_contact)
            before = self.sup.state
            self.sup = d.supervisor
            if self.sup.state == "approach" and before != "approach":
                self._ast = None  # started at the next state
            if self.sup.state == "hold" and before != "hold":
                self._hst = None  # the pose held is the next state's
        self.event("audit", "info" if d.accepted else "warning",
                   verdict_text(ops.op, ops.by, ops.lease, d.accepted, d.reason, before, self.sup.state), ops.t_s)
        if self.sup.state == "approach" and before != "approach":
            A = self._approach()
            why = no_contact if no_contact is not None else f"return to panel asked by {ops.by or '?'}"
            self.event("recovery", "info", f"approach started: {why}; the tool moves toward the panel at "
                       f"{A.speed_mps:g} m/s (at most {A.max_distance_m:g} m, {A.max_time_s:g} s)", ops.t_s)
        elif self.sup.state == "hold" and before != "hold":
            self.event("recovery", "info", f"holding the pose (asked by {ops.by or '?'}, was {before}): the vehicle "
                       "and the arm keep where they are, no contact task; arm to press again", ops.t_s)
        if before == "approach" and self.sup.state != "approach":
            self.event("recovery", "warning", f"approach ended by {ops.op} ({ops.by or '?'}): {self.sup.state}",
                       ops.t_s)

    def _on_pilot(self, msg: Pilot) -> None:
        """A Pilot message: remember it and apply the pilot rule at once (a holder "" disarms a
        controller armed under a lease now, not at the next watchdog tick)."""
        now = time.monotonic()
        with self._lock:
            self._pilot = PilotSeen(msg.holder, msg.lease, now)
        self._check_pilot(now, msg.t_s)

    def _check_pilot(self, now_s: float, t_s: float = 0.0) -> None:
        """Apply the pilot rule (controller.supervisor.on_pilot) at ``now_s`` and say what changed."""
        with self._lock:
            before = self.sup.state
            d = on_pilot(self.sup, self._pilot, now_s, self.pilot_timeout_s)
            self.sup = d.supervisor
        if d.text is not None:
            self.event("pilot", d.severity or "info", d.text, t_s)
            if before == "approach" and self.sup.state != "approach":
                self.event("recovery", "alarm", f"approach ended: {d.text}", t_s)

    def _errors_for(self, inp: ControllerInput, ref) -> np.ndarray:
        """The level-I errors (eq. 8) of a measurement against a reference."""
        kin = self.law.params.kin
        p, R = tool_pose(kin, inp.p_world_vehicle_m, quat_to_rot(inp.q_world_vehicle),
                         inp.q_joints_rad)
        return np.r_[inp.f_meas_N - ref.f_d_N, p[1] - ref.p_d_m[0], p[2] - ref.p_d_m[1],
                     orientation_error(R, ref.R_world_desired)]

    def _on_reference(self, msg: Reference) -> None:
        try:
            cfg, fn = reference_from_message(msg)
        except Exception as exc:  # a reference the controller's model refuses
            self.event("reference", "warning", f"reference refused: {exc}", msg.t_s)
            return
        with self._lock:  # a snapshot: the checks run outside the lock (the law must not wait)
            inp, t0 = self._last_inp, self._t0
            # approach: re-init at contact; hold: at the next arm
            armed = effort_allowed(self.sup) and self.sup.state not in ("approach", "hold")
            P, perf = self.law.params, self.settings.performance
        reasons = []
        if inp is not None and t0 is not None and armed:
            # while armed: the new reference keeps the current errors inside their envelopes and
            # its force keeps the design's floor and ceiling from now on (section 3)
            reasons = envelope_check(P.M_lower, P.M_upper, P.rho_inf, P.decay,
                                     self._errors_for(inp, fn(inp.t_s)), inp.t_s - t0)
            force = force_function(cfg.force)
            start = msg.start_t_s
            reasons += force_band_check(P, perf.force_min_N, perf.force_max_N,
                                        lambda t: force(max(0.0, t - start))[0], inp.t_s, inp.t_s - t0)
        if not reasons:
            with self._lock:
                self.ref_fn = fn
                self.settings = self.settings.model_copy(update={"reference": cfg})
        if reasons:
            self.event("reference", "warning", "reference refused: " + "; ".join(reasons), msg.t_s)
        else:
            try:
                self.pub_active_ref.put(msgspec.structs.replace(msg, seq=self.pub_active_ref.next_seq()))
            except Exception:  # telling observers must never undo the accepted reference
                pass
            self.event("reference", "info", f"new reference from t = {msg.start_t_s:g} s", msg.t_s)

    def _on_params(self, req: ParamsRequest) -> ParamsReply:
        with self._lock:
            if req.op == "get":
                return self._reply(True, [])
            armed = effort_allowed(self.sup) and self.sup.state != "hold"  # the law re-initialises at arm
            if self.sup.state == "approach":
                reply = self._reply(False, ["approaching the panel: change parameters once tracking or disarmed"])
                self.event("audit", "warning", f"params set by {req.by or '?'}: {dict(req.changes)} refused: "
                           "approaching the panel", req.t_s)
                return reply
            new, reasons = apply_changes(self.settings, dict(req.changes), armed=armed)
            law = None
            if new is not None:
                try:
                    law = self.build(new)
                except (ValueError, TypeError) as exc:
                    reasons = [str(exc)]
            if law is not None and armed:  # while armed: the design checks and the current envelope
                running = self._last_inp is not None and self._t0 is not None
                reasons = check_live_change(law.params, self._last_e if running else None,
                                            self._last_inp.t_s - self._t0 if running else None, new)
            ap = self.approach_params
            if law is not None and not reasons and not self._approach_given:
                try:  # [controller.approach] changes take effect at the next approach
                    ap = approach_from_env(cfg=new.controller.approach)
                except ValueError as exc:
                    reasons = [str(exc)]
            accepted = law is not None and not reasons
            if accepted:
                self.settings, self.law, self.approach_params = new, law, ap
            reply = self._reply(accepted, reasons)
        self.event("audit", "info" if accepted else "warning",
                   f"params set by {req.by or '?'}: {dict(req.changes)} "
                   f"{'accepted' if accepted else 'refused: ' + '; '.join(reasons)}", req.t_s)
        return reply

    def _reply(self, accepted: bool, reasons: list[str]) -> ParamsReply:
        params = {k: v for k, v in flatten(self.settings).items()}
        return ParamsReply(robot=self.node.robot, t_s=time.time(), accepted=accepted,
                           reasons=reasons if not accepted else [], params=params)

    # -- the loop ---------------------------------------------------------------------------------

    def _work(self) -> None:
        last_wall = None
        while not self._stop.is_set():
            try:
                msg = self._inbox.get(timeout=0.05)
            except queue.Empty:
                continue
            now = time.monotonic()
            if last_wall is not None:
                dt = now - last_wall
                if dt > 0:
                    self._rate_hz = 0.95 * self._rate_hz + 0.05 / dt if self._rate_hz else 1.0 / dt
            self._last_state_wall = now
            if self._stale:
                self._stale = False
                self.event("watchdog", "info", "state stream back", msg.t_s)
            done = self._answered
            if done is not None and now - done[2] < REPEAT_S and msg == done[0]:
                self.pub_cmd.put(done[1])  # a repeat: the answer already given, the law untouched
                self.stats.repeats += 1
                continue
            last_wall = now
            try:
                self._answer(msg)
            except Exception as exc:  # never die silently: say it, keep serving
                self.event("error", "alarm", f"controller step failed: {type(exc).__name__}: {exc}",
                           msg.t_s)

    def _answer(self, msg: State) -> None:
        inp = ControllerInput(msg.t_s, np.array(msg.p_world_vehicle_m), np.array(msg.q_world_vehicle),
                              np.array(msg.nu_body), np.array(msg.q_joints_rad),
                              np.array(msg.qd_joints_radps), msg.f_meas_N)
        if self.sup.lease:  # bound to the pilot stream: never send effort past its timeout
            self._check_pilot(time.monotonic(), inp.t_s)
        recovery: list[tuple[str, str]] = []
        with self._lock:
            ref = self.ref_fn(inp.t_s)
            atel = None
            if self.sup.state == "hold":
                if self._hst is None:
                    self._hst = hold_init(self.law.params, inp)
                P = self.law.params
                if self._hst is None:  # nothing finite to hold: zero effort, held from the next finite state
                    tau = np.zeros(6 + P.kin.n_joints)
                    atel = HoldTelemetry(inp.t_s, np.zeros(6 + P.kin.n_joints), np.zeros(P.n), np.zeros(P.n), False)
                else:
                    tau, atel, self._hst = hold_step(P, hold_params(self._approach()), self._hst, inp)
            elif self.sup.state == "approach":
                A = self._approach()
                if self._ast is None:
                    self._ast = approach_init(self.law.params, A, inp)
                tau, atel, self._ast = approach_step(self.law.params, A, self._ast, inp, ref)
                if atel.new_phase == "stopping":
                    recovery.append(("alarm", f"approach stopped: {atel.reason}; holding, then disarming"))
                elif atel.phase == "contact":
                    cst = self.law.init(inp, ref)
                    br = getattr(cst, "breach", None)
                    if br is None:  # hand over: the law starts here, new envelopes from the current errors
                        self._cst, self._t0 = cst, inp.t_s
                        self.sup = reinitialised(on_approach_outcome(self.sup, "contact", atel.reason))
                        recovery.append(("info", f"{atel.reason}: law re-initialised at t = {inp.t_s:.3f} s, "
                                                 "tracking"))
                        atel = None
                    else:
                        why = f"the law cannot start at contact (breach on {br.channel}, value {br.value:.3g})"
                        self.sup = on_approach_outcome(self.sup, "failed", why)
                        recovery.append(("alarm", f"approach failed: {why}: disarmed"))
                elif atel.phase == "failed":
                    self.sup = on_approach_outcome(self.sup, "failed", atel.reason)
                    recovery.append(("alarm", f"approach failed: {atel.reason}: disarmed"))
            if atel is None:
                if self._cst is None or self.sup.needs_reinit:
                    self._cst = self.law.init(inp, ref)
                    self._t0 = inp.t_s
                    self.sup = reinitialised(self.sup)
                    q_nom = getattr(self._cst, "q_nominal", None)
                    if self._posture_rad is None and q_nom is not None:
                        # the law's first posture: where the approach brings the arm back to
                        self._posture_rad = tuple(float(x) for x in q_nom)
                tau, tel, self._cst = self.law.step(self._cst, inp, ref)
                if tel.new_breach:
                    self.sup = on_law_breach(self.sup, str(tel.breach_channel))
                self._last_e = np.asarray(tel.e, dtype=float)
            allowed = effort_allowed(self.sup)
            state = self.sup.state
            self._last_inp = inp
            P = self.law.params
        for severity, text in recovery:
            self.event("recovery", severity, text, inp.t_s)
        if atel is not None:
            self._answer_approach(msg, tau, atel, state, allowed, P, ref)
            return
        if tel.new_breach:
            self.event("breach", "alarm", f"breach on {tel.breach_channel} (value "
                       f"{tel.breach_value:.4g}) at t = {tel.breach_t_s:.3f} s: {P.breach_action}",
                       inp.t_s)
        tau = np.asarray(tau, dtype=float) if allowed else np.zeros(len(tau))
        if not np.all(np.isfinite(tau)):  # belt and braces: never NaN to an actuator
            tau = np.zeros(len(tau))
        mode = ("estop" if state == "estop" else "disarmed" if state == "disarmed" else
                "breach-safe" if tel.mode != "tracking" else "tracking")
        self._send(msg, Command(robot=self.node.robot, t_s=inp.t_s, seq=self.pub_cmd.next_seq(),
                                tau=tup(tau), state_seq=msg.seq, step=msg.step, mode=mode, armed=allowed))
        self.stats.states += 1
        self.stats.commands += 1
        if msg.step % self.telemetry_every == 0:
            rho = np.asarray(tel.rho, dtype=float)
            self.pub_tel.put(Telemetry(
                robot=self.node.robot, t_s=inp.t_s, seq=self.pub_tel.next_seq(), e=tup(tel.e),
                rho=tup(rho), lo=tup(-np.asarray(P.M_lower) * rho), hi=tup(np.asarray(P.M_upper) * rho),
                xi=tup(tel.xi), e_zeta=tup(tel.e_zeta), rho_zeta=tup(tel.rho_zeta),
                f_filt_N=float(tel.f_filt_N), breach=bool(tel.breach),
                breach_channel=tel.breach_channel, breach_t_s=tel.breach_t_s,
                breach_value=tel.breach_value, controller_state=state,
                loop_rate_hz=float(self._rate_hz), sample=msg.step))
            self.stats.telemetry += 1

    def _send(self, msg: State, cmd: Command) -> None:
        """Publish the Command answering ``msg``, kept to answer a repeat of it."""
        self._answered = (msg, cmd, time.monotonic())
        self.pub_cmd.put(cmd)

    def _answer_approach(self, msg: State, tau, atel, state: str, allowed: bool, P, ref) -> None:
        """The Command (mode "approach" while approaching, "hold" while holding) and Telemetry of an
        approach or hold step: its errors against the reference, the law's start window (rho = 1)
        as the envelope."""
        tau = np.asarray(tau, dtype=float) if allowed else np.zeros(len(tau))
        if not np.all(np.isfinite(tau)):
            tau = np.zeros(len(tau))
        mode = state if state in ("approach", "hold") else "estop" if state == "estop" else "disarmed"
        self._send(msg, Command(robot=self.node.robot, t_s=msg.t_s, seq=self.pub_cmd.next_seq(), tau=tup(tau),
                                state_seq=msg.seq, step=msg.step, mode=mode, armed=allowed))
        self.stats.states += 1
        self.stats.commands += 1
        if msg.step % self.telemetry_every == 0:
            if isinstance(atel, HoldTelemetry):  # the hold: the errors the law would start from
                inp = self._last_inp
                e = self._errors_for(inp, ref) if atel.finite and inp is not None else np.zeros(6)
                atel = _HoldView(e, np.asarray(atel.e_zeta, dtype=float), float(msg.f_meas_N))
            e = np.asarray(atel.e, dtype=float)
            n = len(atel.e_zeta)
            self.pub_tel.put(Telemetry(
                robot=self.node.robot, t_s=msg.t_s, seq=self.pub_tel.next_seq(), e=tup(e), rho=tup(np.ones(6)),
                lo=tup(-np.asarray(P.M_lower)), hi=tup(np.asarray(P.M_upper)), xi=tup(e),
                e_zeta=tup(atel.e_zeta), rho_zeta=tup(np.ones(n)), f_filt_N=float(atel.f_filt_N), breach=False,
                controller_state=state, loop_rate_hz=float(self._rate_hz), sample=msg.step))
            self.stats.telemetry += 1

    def _watch(self) -> None:
        while not self._stop.wait(0.02):
            if self.sup.lease:
                self._check_pilot(time.monotonic())
            last = self._last_state_wall
            if last is not None and not self._stale and time.monotonic() - last > self.stale_after_s:
                self._stale = True
                self.event("watchdog", "alarm",
                           f"no state for {self.stale_after_s * 1e3:.0f} ms: commanding stopped")


@dataclass(frozen=True)
class _HoldView:
    """What the telemetry of a hold step shows: e (6,), e_zeta (n,), f_filt_N."""

    e: np.ndarray
    e_zeta: np.ndarray
    f_filt_N: float


def verdict_text(op: str, by: str, lease: str, accepted: bool, reason: str, before: str, after: str) -> str:
    """The controller's verdict on an op, as its audit event says it (the console parses it:
    server/node.py ``send_op``, server/words.py)."""
    under = f" under lease {lease!r}" if lease else ""
    return f"{op} by {by or '?'}{under}: {'accepted' if accepted else 'refused'} ({reason}); {before} -> {after}"


def _tupled(x):
    if isinstance(x, dict):
        return {k: _tupled(v) for k, v in x.items()}
    if isinstance(x, list):
        return tuple(_tupled(v) for v in x)
    return x


__all__ = ["ControllerNode", "CHANNELS", "verdict_text", "reference_from_message", "DEFAULT_PILOT_TIMEOUT_S", "PILOT_TIMEOUT_ENV", "pilot_timeout_from_env",
           "APPROACH_SPEED_ENV", "approach_from_env"]
