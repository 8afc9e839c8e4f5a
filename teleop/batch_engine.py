"""The batched offline engine: many scenarios stepped in lockstep as numpy arrays, metrics as `simulate`'s.

`simulate_many(scenarios)` gives the metrics of each scenario, equal to `teleop.engine.simulate(sc).metrics`
(to rounding: the batched laws and plants repeat the scalar ones operation for operation, so the traces
agree bit for bit on this machine, and the metrics are computed by the same `compute_metrics`). Cases of
one lockstep group share the scheme, the timing, the control period, the number of steps and the form of
the scheme's laws (the paper's discrete or sampled laws: `BatchedScheme.group`); within a group each case
has its own delay, parameters, plants, drives, operator profile and noise seed. A group is run in chunks
of at most `BATCH_CASES` cases (fewer when the runs are long, to bound the memory of the trace columns
kept: about 12 float64 columns per step and case).

Batched (`scalar_reason(sc)` is None): a built-in scheme with a batched step (`hil.control.batched`:
paper, with its discrete laws or its sampled ones, pp, pf, wave), in the sampled timing
(`hil.device.plant.SampledPlant`: quantised sensors, one period of latched torque, drive limits, seeded
force noise) or the paper's (`IdealPlant`), any operator profile (evaluated once per step per distinct
profile), no outages, not through CAN.
Falls back to the scalar engine: a scheme without a batched step (a plugin), the paper's target
adaptation, the environment estimator and a wall (a scenario that studies an unknown environment otherwise,
e.g. a drawn environment of `--draws`, is batched: its master renders its configured target); and, after the
lockstep run, any case whose trace went non-finite or hit the drive's count range (where the scalar
engine may raise: such a case is rerun by `simulate`, which gives its exact outcome).
"""

from __future__ import annotations

import json
import math
import random
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from hil.analysis.passivity import channel_energy
from hil.control import batched
from hil.control.batched import MasterArrays, SlaveArrays
from hil.device.scaling import I32_MAX
from hil.plant.operator import make_profile
from hil.plant.world import zoh_discretisation
from teleop.engine import _worlds, compute_metrics, simulate
from teleop.scenario import Scenario

BATCH_CASES = 128  # cases per lockstep chunk, at most
MIN_CHUNK = 4  # cases per lockstep chunk, at least when there are as many (a lockstep run of 2 is about the scalar's)
CHUNK_BYTES = 400e6  # the trace columns of one chunk, at most (long runs take fewer cases per chunk)
_COLUMNS = 12  # float64 columns kept per step and case
DIVERGED = "position diverged beyond 1000 m"


def scalar_reason(sc: Scenario) -> str | None:
    """Why `sc` runs in the scalar engine, or None when it is batched."""
    b = batched.get(sc.controller)
    if b is None:
        return f"scheme {sc.controller!r} has no batched step"
    if not b.supports(sc.params):
        return f"the parameters of {sc.controller!r} are not batched (target adaptation)"
    if sc.estimator.enabled:
        return "the environment estimator is not batched"
    if sc.wall_m is not None:
        return "a wall is not batched"
    if sc.overruns.fraction:
        return "missed deadlines (overruns) are not batched"
    return None


def group_key(sc: Scenario) -> tuple[Any, ...]:
    """Scenarios with equal keys can run in one lockstep group: the scheme, the timing, the control period,
    the number of steps and the scheme's `group` of the parameters (the paper's: the form of its laws)."""
    dt = sc.control_period_s
    b = batched.get(sc.controller)
    return (sc.controller, sc.paper, dt, int(round(sc.duration_s / dt)), None if b is None else b.group(sc.params))


def chunk_cases(sc: Scenario) -> int:
    """The largest chunk for `sc`'s group (bounded by BATCH_CASES and CHUNK_BYTES)."""
    steps = int(round(sc.duration_s / sc.control_period_s))
    return max(1, min(BATCH_CASES, int(CHUNK_BYTES // (8 * _COLUMNS * max(steps, 1)))))


def plan(scenarios: Sequence[Scenario], parts: int = 1) -> list[list[int]]:
    """Indices of `scenarios` in units of work: lockstep chunks of batchable cases with one key (about `parts`
    chunks per group, of MIN_CHUNK cases at least and `chunk_cases` at most, sizes as equal as possible), and
    one unit per case for the scalar engine (those it does not batch, and a batchable case alone in its group:
    a lockstep run of one case is slower than the scalar engine's)."""
    groups: dict[tuple[Any, ...], list[int]] = {}
    units: list[list[int]] = []
    for i, sc in enumerate(scenarios):
        if scalar_reason(sc) is None:
            groups.setdefault(group_key(sc), []).append(i)
        else:
            units.append([i])
    for members in groups.values():
        cap = chunk_cases(scenarios[members[0]])
        size = min(cap, max(MIN_CHUNK, math.ceil(len(members) / max(parts, 1))))
        count = math.ceil(len(members) / size)
        if size >= MIN_CHUNK and len(members) < MIN_CHUNK * count:  # below the floor: fewer chunks (<= cap still)
            count = max(1, len(members) // MIN_CHUNK)
        units[:0] = [list(c) for c in np.array_split(np.array(members), count)]
    return [[int(i) for i in u] for u in units]


def simulate_many(scenarios: Sequence[Scenario], parts: int = 1) -> list[dict[str, Any]]:
    """The metrics of each scenario (as `simulate(sc).metrics`), batched where possible; an exception of
    the scalar engine on a fallback case propagates, as from `simulate`."""
    out: list[dict[str, Any] | None] = [None] * len(scenarios)
    for unit in plan(scenarios, parts):
        for i, metrics in zip(unit, run_unit([scenarios[i] for i in unit]), strict=True):
            out[i] = metrics
    return [m for m in out if m is not None]


def run_unit(scenarios: Sequence[Scenario]) -> list[dict[str, Any]]:
    """One unit of `plan`: a lockstep chunk, or a single case in the scalar engine."""
    if len(scenarios) == 1:
        return [simulate(scenarios[0]).metrics]
    results = lockstep(scenarios)
    return [simulate(sc).metrics if m is None else m for sc, m in zip(scenarios, results, strict=True)]


class _Plants:
    """Both sides' plants behind their drives, stacked: lanes [0, n) the masters' (device and hand), [n, 2n) the
    slaves' (robot and environment). Per-lane constants and state; the float operations of `SampledPlant` /
    `IdealPlant` over `DeviceHandWorld` / `RobotEnvironmentWorld` (no wall), lane by lane."""

    def __init__(self, scenarios: Sequence[Scenario], dt: float, ideal: bool) -> None:
        worlds = [_worlds(sc) for sc in scenarios]
        bodies = [w[0].body for w in worlds] + [w[1].body for w in worlds]
        zoh = np.array([zoh_discretisation(b.mass_kg, b.damping_nspm, b.stiffness_npm, dt) for b in bodies])
        self.p00, self.p01, self.p10, self.p11, self.b0, self.b1 = (np.ascontiguousarray(c) for c in zoh.T)
        self.M = np.array([b.mass_kg for b in bodies])
        self.B = np.array([b.damping_nspm for b in bodies])
        self.K = np.array([b.stiffness_npm for b in bodies])
        # the force sensor: the hand's reaction on the master (f_h = f_h* - this), the environment's on the slave
        sensed = [sc.hand for sc in scenarios] + [sc.environment for sc in scenarios]
        self.s_m = np.array([z.mass_kg for z in sensed])
        self.s_b = np.array([z.damping_nspm for z in sensed])
        self.s_k = np.array([z.stiffness_npm for z in sensed])
        n2 = 2 * len(scenarios)
        self.n = len(scenarios)
        self.x = np.zeros(n2)
        self.v = np.zeros(n2)
        self.actuator = np.zeros(n2)  # the force of the last advance (N), still applied
        self.ideal = ideal
        if ideal:
            self.limit_n = np.full(n2, math.inf)
            self.neg_limit_n = -self.limit_n
            return
        drives = [sc.master_drive for sc in scenarios] + [sc.slave_drive for sc in scenarios]
        self.inc = np.array([d.increments_per_m for d in drives])
        self.res = np.array([d.force_resolution_n for d in drives])
        ranges = [d.force_sensor.count_range for d in drives]
        self.f_low = np.array([float(lo) for lo, _ in ranges])
        self.f_high = np.array([float(hi) for _, hi in ranges])
        self.rated = np.array([d.rated_force_n for d in drives])
        self.max_permille = np.array([float(d.max_torque_permille) for d in drives])
        self.min_permille = -self.max_permille
        self.limit_n = np.array([d.max_force_n for d in drives])
        self.neg_limit_n = -self.limit_n
        self.pending = np.zeros(n2)  # per mille, latched at the next read
        self.latched = np.zeros(n2)

    def sense(self, external: np.ndarray) -> np.ndarray:
        """The true force sensor readings (N), with `external` the operator's force (0 on the slave lanes)."""
        acc = (self.actuator + external - self.B * self.v - self.K * self.x) / self.M
        f = self.s_m * acc + self.s_b * self.v + self.s_k * self.x
        n = self.n
        np.subtract(external[:n], f[:n], out=f[:n])  # f_h = f_h* - (M_h a + B_h v + K_h x)
        return f

    def read(self, f_true: np.ndarray, x_out: np.ndarray, v_out: np.ndarray, f_out: np.ndarray) -> None:
        """The sensed x (m), v (m/s), f (N) into the out arrays, from the true force f_true (N); latch the
        pending torque."""
        if self.ideal:
            x_out[:], v_out[:], f_out[:] = self.x, self.v, f_true
            return
        inc = self.inc
        # counts beyond the I32 range are not clamped here: such a case is rerun (`_metrics`)
        xc = np.rint(self.x * inc) + 0.0  # + 0.0: no -0.0 (an int count has no sign of zero)
        vc = np.rint(self.v * inc) + 0.0
        fc = np.rint(np.minimum(np.maximum(f_true / self.res, self.f_low), self.f_high)) + 0.0
        self.latched = self.pending
        np.divide(xc, inc, out=x_out)
        np.divide(vc, inc, out=v_out)
        np.multiply(fc, self.res, out=f_out)

    def write(self, u: np.ndarray, external: np.ndarray) -> None:
        """Command u (N, clamped) and advance one period with `external` (N) added to the applied force."""
        if self.ideal:
            force = u
        else:
            permille = u * 1000.0 / self.rated
            self.pending = np.rint(np.minimum(np.maximum(permille, self.min_permille), self.max_permille)) + 0.0
            force = self.latched * self.rated / 1000.0
        self.actuator = force
        f = force + external
        x, v = self.x, self.v
        self.x = self.p00 * x + self.p01 * v + self.b0 * f
        self.v = self.p10 * x + self.p11 * v + self.b1 * f


def _clamp(u: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """`hil.runtime.clamp.clamp` of each case, low = -high (NaN passes: maximum and minimum propagate it)."""
    return np.minimum(np.maximum(u, low), high)


def _profiles(scenarios: Sequence[Scenario], steps: int, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """The operator's force (N) at each step's sample time and at its midpoint, (steps, 2 cases): the masters'
    lanes, then 0 on the slaves' (whose worlds have no external force). The master world's clock is a running
    sum of dt, as `CoupledBody` keeps it; each distinct profile is evaluated once per instant."""
    keys: dict[str, int] = {}
    index = []
    for sc in scenarios:
        index.append(keys.setdefault(json.dumps(sc.operator, sort_keys=True, default=str), len(keys)))
    profiles: list[Callable[[float], float]] = [None] * len(keys)  # type: ignore[list-item]
    for sc, i in zip(scenarios, index, strict=True):
        if profiles[i] is None:
            profiles[i] = make_profile(sc.operator).force_n
    now = np.empty((steps, len(profiles)))
    mid = np.empty((steps, len(profiles)))
    t = 0.0
    half = 0.5 * dt
    for k in range(steps):
        for j, f in enumerate(profiles):
            now[k, j] = f(t)
            mid[k, j] = f(t + half)
        t += dt
    n = len(scenarios)
    out_now, out_mid = np.zeros((steps, 2 * n)), np.zeros((steps, 2 * n))
    out_now[:, :n], out_mid[:, :n] = now[:, index], mid[:, index]
    return out_now, out_mid


def _noise(scenarios: Sequence[Scenario], steps: int) -> np.ndarray | None:
    """The force-sensor noise (N) of each step (steps, 2 cases): the draws of each side's `ServoAxis` (seeded
    with the scenario's seed on the master, seed + 1 on the slave); None without noise."""
    if not any(sc.force_noise_std_n > 0 for sc in scenarios):
        return None
    n = len(scenarios)
    out = np.zeros((steps, 2 * n))
    for i, sc in enumerate(scenarios):
        if sc.force_noise_std_n > 0:
            std = sc.force_noise_std_n
            for lane, seed in ((i, sc.seed), (n + i, sc.seed + 1)):
                rng = random.Random(seed)
                out[:, lane] = [rng.gauss(0.0, std) for _ in range(steps)]
    return out


def lockstep(scenarios: Sequence[Scenario]) -> list[dict[str, Any] | None]:
    """Run scenarios of one `group_key` together; the metrics of each, or None for a case to rerun in the
    scalar engine (its trace went non-finite or reached the drive's count range).

    Per period k, as `simulate`: both sides' sensors (the master's world first in the scalar engine, but the
    two worlds are independent until their samples cross the channel), the master's law on the slave's sample
    of max(d, 1) periods ago, the slave's on the master's of d periods ago (this period's when d = 0), the
    clamps, the slave's safe hold (always tracking: without outages every period brings a fresh sample),
    the drives and one period of both worlds."""
    sc0 = scenarios[0]
    key = group_key(sc0)
    if any(group_key(sc) != key or scalar_reason(sc) is not None for sc in scenarios):
        raise ValueError("lockstep: the scenarios are not one batchable group")
    scheme = batched.get(sc0.controller)
    assert scheme is not None
    n = len(scenarios)
    dt = sc0.control_period_s
    steps = key[3]
    ideal = sc0.paper
    d = np.array([int(round(sc.delay_ms * 1e-3 / dt)) for sc in scenarios])
    d_master = np.maximum(d, 1)
    depth = int(d_master.max())
    params = [sc.params for sc in scenarios]
    master_law = scheme.make_master(params, dt)
    slave_law = scheme.make_slave(params, dt)
    plants = _Plants(scenarios, dt, ideal)
    hold = np.array([-sc.safe_hold.damping_nspm for sc in scenarios])
    ext_now, ext_mid = _profiles(scenarios, steps, dt)
    noise = None if ideal else _noise(scenarios, steps)  # the paper's timing has exact sensors
    noisy = np.tile(np.array([sc.force_noise_std_n > 0 for sc in scenarios]), 2)
    # the samples sent (row depth + k: period k, the rows before it: the peer at rest), master lanes then slave
    # lanes; the laws' commands and variables
    rows = depth + steps
    hx, hv, hf, hw = (np.zeros((rows, 2 * n)) for _ in range(4))
    u_law, s_law = np.zeros((steps, 2 * n)), np.zeros((steps, 2 * n))
    flat_x, flat_v, flat_f, flat_w = (a.reshape(-1) for a in (hx, hv, hf, hw))
    lane = np.arange(n)
    # flat index, at k = 0, of what each lane receives: the masters the slaves' samples, the slaves the masters'
    received = np.concatenate(((depth - d_master) * 2 * n + n + lane, (depth - d) * 2 * n + lane))
    to_master, to_slave = received[:n], received[n:]
    zero = np.zeros(n)
    done = np.zeros(n, dtype=bool)  # diverged or non-finite: nothing more to compute for it
    ran = steps
    with np.errstate(all="ignore"):
        for k in range(steps):
            r = depth + k
            f_true = plants.sense(ext_now[k])
            if noise is not None:
                f_true = np.where(noisy, f_true + noise[k], f_true)
            plants.read(f_true, hx[r], hv[r], hf[r])
            at = received + k * 2 * n
            gx, gv, gf = flat_x.take(at), flat_v.take(at), flat_f.take(at)
            x, v, f = hx[r], hv[r], hf[r]
            w_s = flat_w.take(to_master + k * 2 * n) if scheme.waves else zero
            cm = master_law.step(x[:n], v[:n], f[:n], SlaveArrays(gx[:n], gv[:n], gf[:n], w_s))
            if scheme.waves:
                hw[r, :n] = cm.wave
                w_m = flat_w.take(to_slave + k * 2 * n)
            else:
                w_m = zero
            cs = slave_law.step(x[n:], v[n:], f[n:], MasterArrays(gx[n:], gv[n:], gf[n:], w_m))
            if scheme.waves:
                hw[r, n:] = cs.wave
            u = u_law[k]
            u[:n], u[n:] = cm.u_n, cs.u_n
            s_law[k, :n], s_law[k, n:] = cm.s, cs.s
            command = np.minimum(np.maximum(u, plants.neg_limit_n), plants.limit_n)  # hil.runtime.clamp, NaN passes
            if ideal:  # the safe hold, tracking (weight 1): w u + (1 - w) (-damping v_s)
                command[n:] = 1.0 * command[n:] + 0.0 * (hold * v[n:])
            # sampled: that is u itself but for the sign of a zero (v_s is a finite count), which the drive's
            # integer per mille does not keep
            plants.write(command, ext_mid[k])
            if k % 256 == 255:
                block = slice(r - 255, r + 1)
                ok = np.abs(hx[block]) < 1e3
                done |= ~(ok[:, :n] & ok[:, n:]).all(axis=0)
                if done.all():
                    ran = k + 1
                    break
    # case-major copies, so that each case's columns are contiguous
    hist = {name: np.ascontiguousarray(a[: depth + ran].T) for name, a in (("x", hx), ("v", hv), ("f", hf))}
    cols = {name: np.ascontiguousarray(a[:ran].T) for name, a in (("u", u_law), ("s", s_law))}
    return [_metrics(sc, i, n, hist, cols, depth, int(d[i]), int(d_master[i]), ran, dt, ideal)
            for i, sc in enumerate(scenarios)]  # fmt: skip


def _metrics(
    sc: Scenario, i: int, n: int, hist: dict[str, np.ndarray], cols: dict[str, np.ndarray], depth: int, d: int,
    d_master: int, ran: int, dt: float, ideal: bool,
) -> dict[str, Any] | None:  # fmt: skip
    """Case i's metrics from its columns (lanes i and n + i; cut where the scalar engine stops), or None to
    rerun it in the scalar engine."""
    m, s = i, n + i
    x_m, x_s = hist["x"][m, depth : depth + ran], hist["x"][s, depth : depth + ran]
    bad = np.flatnonzero(~((np.abs(x_m) < 1e3) & (np.abs(x_s) < 1e3)))
    length, reason = (int(bad[0]) + 1, DIVERGED) if bad.size else (ran, None)
    now = slice(depth, depth + length)
    trace: dict[str, np.ndarray] = {"t": np.arange(length) * dt}
    for name, lane, col in (("x_m", m, "x"), ("dx_m", m, "v"), ("f_h", m, "f"), ("x_s", s, "x"), ("dx_s", s, "v"),
                            ("f_e", s, "f")):  # fmt: skip
        trace[name] = hist[col][lane, now].copy()
    for name, lane, col in (("u_m", m, "u"), ("u_s", s, "u"), ("s_m", m, "s"), ("s_s", s, "s")):
        trace[name] = cols[col][lane, :length].copy()
    to_slave = slice(depth - d, depth - d + length)
    to_master = slice(depth - d_master, depth - d_master + length)
    x_md, f_hd = hist["x"][m, to_slave], hist["f"][m, to_slave]
    x_sd, f_ed = hist["x"][s, to_master], hist["f"][s, to_master]
    trace["e_p"] = x_md - trace["x_s"]
    trace["e_f"] = f_hd - trace["f_e"]
    trace["x_m_delayed"], trace["f_h_delayed"] = x_md.copy(), f_hd.copy()
    trace["x_s_delayed"], trace["f_e_delayed"] = x_sd.copy(), f_ed.copy()
    if not all(np.isfinite(trace[c]).all() for c in ("x_m", "dx_m", "f_h", "x_s", "dx_s", "f_e", "u_m", "u_s",
                                                    "s_m", "s_s")):  # fmt: skip
        return None  # the scalar engine may have raised (round(nan), a non-finite paper command): rerun
    if not ideal:  # a count beyond the drive's I32: the scalar engine clamps it, or raises on an infinite value
        for name, drive in (("x_m", sc.master_drive), ("dx_m", sc.master_drive), ("x_s", sc.slave_drive),
                            ("dx_s", sc.slave_drive)):  # fmt: skip
            if np.any(np.abs(trace[name]) >= I32_MAX / drive.increments_per_m):
                return None
    trace["hold_weight"] = np.ones(length)
    if sc.studies_environment:  # the unknown-environment metrics read the target the master rendered
        # without target adaptation (not batched) a master renders its configured target all along, with no offset
        model = sc.scheme.environment_model(sc.params)
        rendered = (math.nan,) * 4 if model is None else (model.mass_kg, model.damping_nspm, model.stiffness_npm, 0.0)
        for f, value in zip(("m", "b", "k", "f0"), rendered, strict=True):
            trace[f"target_{f}"] = np.full(length, value)
            trace[f"est_{f}"] = np.full(length, math.nan)  # no estimator (not batched)
    trace["passivity_j"] = channel_energy(trace["t"], trace["f_h"], trace["dx_m"], trace["f_e"], trace["dx_s"])
    return compute_metrics(sc, trace, reason)
