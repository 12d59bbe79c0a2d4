"""The offline closed loop's compiled body: a block of loop ticks in one call (issue 12, item 3).

``closed_loop_kernel`` is uvms/loop.py's tick, for the case that covers most runs (the ideal
sensing of sim/sensors.py ``measure``, the PPC law of controller/ppc_kernel.py, no injected
fault): at a control tick, sample the sensors, pack the input, step the law; at every tick, log
the true state and what the loop knows into preallocated arrays, then integrate the plant over
the tick. It calls the same kernels the Python loop calls through their wrappers
(``measure_kernel``, ``ppc_kernel``, ``plant_step_kernel``), in the same order, on the same random
stream, so its rows are the Python loop's bit for bit (tests/uvms/test_loop_compiled.py).

The carried state lives in arrays the kernel updates in place (``x``, ``contact``, ``v_current``,
``tau``, ``mem``, ``tel``, the sensor filters) and in ``carry`` (``CA_*``): the loop can stop after
any tick and go on with the next call.
"""

from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic

from uvms.controller.ppc_kernel import input_layout_kernel, memory_layout_kernel, output_layout_kernel, ppc_kernel
from uvms.controller.references import REF_COLUMNS
from uvms.sim.current import advance_current_kernel
from uvms.sim.plant import plant_step_kernel
from uvms.sim.sensors import measure_kernel

# the references, one row per tick (``refs``, controller/references.py ``CompiledReference.table``):
# as controller/ppc.py ``pack_input`` lays them out
RF_T, RF_FD, RF_FDOT, RF_PD, RF_PDOT, RF_RD, RF_OMEGA = 0, 1, 2, 3, 5, 7, 16
N_RF = REF_COLUMNS
# ``carry``: the time, the last measured force, the breach events so far, whether a breach was
# latched at the last control step, whether ``u_first`` is still to be used (1) or spent (0),
# whether the loop stopped on a breach (1)
CA_T, CA_F_MEAS, CA_EVENTS, CA_WAS_BREACHED, CA_FIRST, CA_STOPPED = range(6)
N_CA = 6


# the parts of a tick in ``cycles`` (columns): the sensors, the law, the log, the plant
CY_SENSORS, CY_LAW, CY_LOG, CY_PLANT = range(4)


@intrinsic
def _cycles(typingctx):
    """The CPU's cycle counter (LLVM's readcyclecounter: rdtsc on x86), for ``uvms bench
    controller``'s split of a tick; converted to seconds against the wall clock by the caller.
    Read only when a caller asks for the split (``tick_costs``): on some ARM boards the counter is
    privileged, and a run that does not ask never executes it."""
    def codegen(context, builder, signature, args):
        fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(ir.IntType(64), []),
                                            "llvm.readcyclecounter")
        return builder.call(fn, [])
    return types.int64(), codegen


@njit(cache=True)
def tel_size(n):
    """The logged telemetry's width for n = dim(zeta): f_filt, xi (6), e_zeta (n), rho_zeta (n),
    breach (0/1), mode (0 tracking, 1 breach-safe)."""
    return 1 + 6 + 2 * n + 2


@njit(cache=True)
def closed_loop_kernel(k0, k1, n_samples, ticks_per_control, period_s, carry, x, contact, v_current, tau, mem, tel,
                       wrist_filt, cells_filt, u_first,
                       physics_step_s, per_tick, B_thr, w_thr, thr_min, thr_max, actuated, m, cv,
                       loadcells, nz, corners,
                       sc, ch, dv, vidx, dh, r_b0, R_b0, R_nt, qlim,
                       refs, LX, LC, LFM, LTEL, LTAU, LV, ev_k, ev_t, ev_mem, stop_on_breach, cycles, rng):
    """Ticks k0 .. k1 - 1 of the loop; returns the tick after the last one run (k1, or the tick
    after a breach when ``stop_on_breach``, with ``carry[CA_STOPPED]`` set). Row k of the logs (``LX`` state, ``LC`` contact,
    ``LFM`` measured force, ``LTEL`` telemetry as ``tel_size``, ``LTAU`` effort, ``LV`` the
    current's state) is the loop at the start of tick k, as uvms/loop.py logs it. A breach event
    (a new breach, or one latched by the law's init) records its tick, time and the law's memory
    in ``ev_k``/``ev_t``/``ev_mem`` (at most their length; counted in ``carry[CA_EVENTS]``).
    ``cycles`` (n_samples, 4) int64, or (0, 4) for none: each tick's parts in CPU cycles (``CY_*``)."""
    nj = dh.shape[0]
    nv = vidx.shape[0]
    n = nv + nj
    U = input_layout_kernel(nj)
    O = output_layout_kernel(nj, n)
    S = memory_layout_kernel(n, nj)
    L = m.layout
    t = carry[CA_T]
    timed = cycles.shape[0] > 0
    for k in range(k0, k1):
        c0 = _cycles() if timed else 0
        c1 = c2 = c0
        if k % ticks_per_control == 0:
            if carry[CA_FIRST] != 0.0:  # the first input: measured (and the law initialised) by the caller
                u = u_first
                carry[CA_FIRST] = 0.0
            else:
                pm, qm, num, qjm, qdjm, fm, _, wf, cf = measure_kernel(
                    loadcells, nz, corners, x[L.i_p:L.i_p + 3].copy(), x[L.i_q:L.i_q + 4].copy(),
                    x[L.i_nu:L.i_nu + 6].copy(), x[L.i_qj:L.i_qj + nj].copy(), x[L.i_qjd:L.i_qjd + nj].copy(),
                    contact[1:4].copy(), contact[0], contact[5:7].copy(), wrist_filt, cells_filt, period_s, rng)
                wrist_filt[:] = wf
                cells_filt[:] = cf
                u = np.empty(U.size)
                u[U.t] = t
                u[U.p:U.p + 3] = pm
                u[U.q:U.q + 4] = qm
                u[U.nu:U.nu + 6] = num
                u[U.qj:U.qj + nj] = qjm
                u[U.qjd:U.qjd + nj] = qdjm
                u[U.f_meas] = fm
                u[U.f_d] = refs[k, RF_FD]
                u[U.fdot_d] = refs[k, RF_FDOT]
                u[U.p_d:U.p_d + 2] = refs[k, RF_PD:RF_PD + 2]
                u[U.pdot_d:U.pdot_d + 2] = refs[k, RF_PDOT:RF_PDOT + 2]
                u[U.R_d:U.R_d + 9] = refs[k, RF_RD:RF_RD + 9]
                u[U.omega_d:U.omega_d + 3] = refs[k, RF_OMEGA:RF_OMEGA + 3]
            if timed:
                c1 = _cycles()
            carry[CA_F_MEAS] = u[U.f_meas]
            out, s_new = ppc_kernel(sc, ch, dv, vidx, dh, r_b0, R_b0, R_nt, qlim, u, mem)
            mem[:] = s_new
            tau[:] = out[O.tau:O.e]
            breach = mem[S.breach_code] >= 0.0
            tel[0] = out[O.f_filt]
            tel[1:7] = out[O.xi:O.xi + 6]
            tel[7:7 + n] = out[O.e_zeta:O.e_zeta + n]
            tel[7 + n:7 + 2 * n] = out[O.rho_zeta:O.rho_zeta + n]
            tel[7 + 2 * n] = 1.0 if breach else 0.0
            tel[8 + 2 * n] = 0.0 if mem[S.mode] == 0.0 else 1.0
            # a breach latched inside init() has no new_breach step of its own: report it too
            if out[O.new_breach] != 0.0 or (breach and carry[CA_WAS_BREACHED] == 0.0):
                i = int(carry[CA_EVENTS])
                if i < ev_k.shape[0]:
                    ev_k[i] = k
                    ev_t[i] = t
                    ev_mem[i, :] = mem
                carry[CA_EVENTS] = i + 1
            carry[CA_WAS_BREACHED] = 1.0 if breach else 0.0
            if timed:
                c2 = _cycles()
        LX[k, :] = x
        LC[k, :] = contact
        LFM[k] = carry[CA_F_MEAS]
        LTEL[k, :] = tel
        LTAU[k, :] = tau
        LV[k, :] = v_current
        c3 = _cycles() if timed else 0
        if stop_on_breach and tel[7 + 2 * n] != 0.0:
            carry[CA_T] = t
            carry[CA_STOPPED] = 1.0
            return k + 1
        if k < n_samples - 1:
            t, x_new, _, _, c = plant_step_kernel(t, x, tau, physics_step_s, per_tick, B_thr, w_thr,
                                                  thr_min, thr_max, actuated, m, cv, v_current)
            x[:] = x_new
            contact[:] = c
            v_current[:] = advance_current_kernel(cv, v_current, physics_step_s * per_tick, rng)
        if timed:
            c4 = _cycles()
            cycles[k, CY_SENSORS], cycles[k, CY_LAW] = c1 - c0, c2 - c1
            cycles[k, CY_LOG], cycles[k, CY_PLANT] = c3 - c2, c4 - c3
    carry[CA_T] = t
    return k1
