"""The batched offline engine: many scenarios stepped in lockstep as numpy arrays, metrics as `simulate`'s.

`simulate_many(scenarios)` gives the metrics of each scenario, equal to `teleop.engine.simulate(sc).metrics`
(to rounding: the batched laws and plants repeat the scalar ones operation for operation, so the traces
agree bit for bit on this machine, and the metrics are computed by the same `compute_metrics`). Cases of
one lockstep group share the scheme, the timing, the control period and the number of steps; within a
group each case has its own delay, parameters, plants, drives, operator profile and noise seed. A group
is run in chunks of at most `BATCH_CASES` cases (fewer when the runs are long, to bound the memory of the
trace columns kept: about 12 float64 columns per step and case).

Batched (`scalar_reason(sc)` is None): a built-in scheme with a batched step (`hil.control.batched`:
paper, pp, pf, wave), in the sampled timing (`hil.device.plant.SampledPlant`: quantised sensors, one
period of latched torque, drive limits, seeded force noise) or the paper's (`IdealPlant`), any operator
profile (evaluated once per step per distinct profile), no outages, not through CAN.
Falls back to the scalar engine: a scheme without a batched step (a plugin), the paper's target
adaptation, the environment estimator, a wall, and any scenario that studies an unknown environment
(`Scenario.studies_environment`: its metrics need the estimate and target columns); and, after the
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
    if sc.studies_environment:
        return "the unknown-environment metrics are not batched"
    return None


def group_key(sc: Scenario) -> tuple[Any, ...]:
    """Scenarios with equal keys can run in one lockstep group."""
    dt = sc.control_period_s
    return (sc.controller, sc.paper, dt, int(round(sc.duration_s / dt)))


def chunk_cases(sc: Scenario) -> int:
    """The largest chunk for `sc`'s group (bounded by BATCH_CASES and CHUNK_BYTES)."""
    steps = int(round(sc.duration_s / sc.control_period_s))
    return max(1, min(BATCH_CASES, int(CHUNK_BYTES // (8 * _COLUMNS * max(steps, 1)))))


def plan(scenarios: Sequence[Scenario], parts: int = 1) -> list[list[int]]:
    """Indices of `scenarios` in units of work: lockstep chunks of batchable cases with one key (about `parts`
    chunks or more per group, none larger than `chunk_cases`), and one unit per scalar case."""
    groups: dict[tuple[Any, ...], list[int]] = {}
    units: list[list[int]] = []
    for i, sc in enumerate(scenarios):
        if scalar_reason(sc) is None:
            groups.setdefault(group_key(sc), []).append(i)
        else:
            units.append([i])
    for members in groups.values():
        size = min(chunk_cases(scenarios[members[0]]), max(1, math.ceil(len(members) / max(parts, 1))))
        units[:0] = [members[j : j + size] for j in range(0, len(members), size)]
    return units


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
    if len(scenarios) == 1 and scalar_reason(scenarios[0]) is not None:
        return [simulate(scenarios[0]).metrics]
    results = lockstep(scenarios)
    return [simulate(sc).metrics if m is None else m for sc, m in zip(scenarios, results, strict=True)]


class _Side:
    """Per-case constants and state of one side's plant behind its drive."""

    def __init__(self, worlds: Sequence[Any], drives: Sequence[Any], dt: float, ideal: bool) -> None:
        bodies = [w.body for w in worlds]
        zoh = np.array([zoh_discretisation(b.mass_kg, b.damping_nspm, b.stiffness_npm, dt) for b in bodies])
        self.p00, self.p01, self.p10, self.p11, self.b0, self.b1 = (np.ascontiguousarray(c) for c in zoh.T)
        self.M = np.array([b.mass_kg for b in bodies])
        self.B = np.array([b.damping_nspm for b in bodies])
        self.K = np.array([b.stiffness_npm for b in bodies])
        n = len(worlds)
        self.x = np.zeros(n)
        self.v = np.zeros(n)
        self.actuator = np.zeros(n)  # the force of the last advance (N), still applied
        self.ideal = ideal
        if ideal:
            self.limit_n = np.full(n, math.inf)
            self.neg_limit_n = -self.limit_n
            return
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
        self.pending = np.zeros(n)  # per mille, latched at the next read
        self.latched = np.zeros(n)

    def read(self, f_true: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The sensed x (m), v (m/s), f (N) from the true force f_true (N), and latch the pending torque."""
        if self.ideal:
            return self.x, self.v, f_true
        inc = self.inc
        # counts beyond the I32 range are not clamped here: such a case is rerun (`_metrics`)
        xc = np.rint(self.x * inc) + 0.0  # + 0.0: no -0.0 (an int count has no sign of zero)
        vc = np.rint(self.v * inc) + 0.0
        fc = np.rint(np.minimum(np.maximum(f_true / self.res, self.f_low), self.f_high)) + 0.0
        self.latched = self.pending
        return xc / inc, vc / inc, fc * self.res

    def write(self, u: np.ndarray, external: Any) -> None:
        """Command u (N) and advance one period with `external` (N) added to the applied force."""
        if self.ideal:
            force = u
        else:
            lim = self.max_permille
            permille = u * 1000.0 / self.rated
            self.pending = np.rint(np.minimum(np.maximum(permille, self.min_permille), lim)) + 0.0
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
    """The operator's force (N) at each step's sample time and at its midpoint, (steps, cases) or (steps, 1),
    on the master world's clock (a running sum of dt, as `CoupledBody` keeps it)."""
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
    if len(profiles) > 1:
        idx = np.array(index)
        return now[:, idx], mid[:, idx]
    return now, mid


def _noise(scenarios: Sequence[Scenario], steps: int, offset: int) -> np.ndarray | None:
    """The force-sensor noise (N) of each step (steps, cases), the draws of `ServoAxis` with seed + offset;
    None without noise."""
    if not any(sc.force_noise_std_n > 0 for sc in scenarios):
        return None
    out = np.zeros((steps, len(scenarios)))
    for i, sc in enumerate(scenarios):
        if sc.force_noise_std_n > 0:
            rng = random.Random(sc.seed + offset)
            std = sc.force_noise_std_n
            out[:, i] = [rng.gauss(0.0, std) for _ in range(steps)]
    return out


def lockstep(scenarios: Sequence[Scenario]) -> list[dict[str, Any] | None]:
    """Run scenarios of one `group_key` together; the metrics of each, or None for a case to rerun in the
    scalar engine (its trace went non-finite or reached the drive's count range)."""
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
    worlds = [_worlds(sc) for sc in scenarios]
    m = _Side([w[0] for w in worlds], [sc.master_drive for sc in scenarios], dt, ideal)
    s = _Side([w[1] for w in worlds], [sc.slave_drive for sc in scenarios], dt, ideal)
    hand_m = np.array([sc.hand.mass_kg for sc in scenarios])
    hand_b = np.array([sc.hand.damping_nspm for sc in scenarios])
    hand_k = np.array([sc.hand.stiffness_npm for sc in scenarios])
    env_m = np.array([sc.environment.mass_kg for sc in scenarios])
    env_b = np.array([sc.environment.damping_nspm for sc in scenarios])
    env_k = np.array([sc.environment.stiffness_npm for sc in scenarios])
    hold_damping = np.array([-sc.safe_hold.damping_nspm for sc in scenarios])
    ext_now, ext_mid = _profiles(scenarios, steps, dt)
    single = ext_now.shape[1] == 1
    noise_m = noise_s = None
    if not ideal:
        noise_m, noise_s = _noise(scenarios, steps, 0), _noise(scenarios, steps, 1)
    noisy_m = np.array([sc.force_noise_std_n > 0 for sc in scenarios])
    # history (rows depth + k: period k; the rows before: the peer at rest) and the other trace columns
    rows = depth + steps
    hist = {name: np.zeros((rows, n)) for name in ("x_m", "dx_m", "f_h", "w_m", "x_s", "dx_s", "f_e", "w_s")}
    cols = {name: np.zeros((steps, n)) for name in ("u_m", "u_s", "s_m", "s_s")}
    flat = {name: a.reshape(-1) for name, a in hist.items()}
    lane = np.arange(n)
    from_master = (depth - d) * n + lane  # flat index of the sample the slave receives at k = 0
    from_slave = (depth - d_master) * n + lane
    done = np.zeros(n, dtype=bool)  # diverged or non-finite: nothing more to compute for it
    ran = steps
    with np.errstate(all="ignore"):
        for k in range(steps):
            # the master: the slave's sample of d_master periods ago, its sensors, its law, its drive
            at = from_slave + k * n
            sd = SlaveArrays(flat["x_s"].take(at), flat["dx_s"].take(at), flat["f_e"].take(at), flat["w_s"].take(at))
            en = ext_now[k, 0] if single else ext_now[k]
            acc = (m.actuator + en - m.B * m.v - m.K * m.x) / m.M
            f_h = en - (hand_m * acc + hand_b * m.v + hand_k * m.x)
            if noise_m is not None:
                f_h = np.where(noisy_m, f_h + noise_m[k], f_h)
            xm, vm, fh = m.read(f_h)
            cm = master_law.step(xm, vm, fh, sd)
            m.write(_clamp(cm.u_n, m.neg_limit_n, m.limit_n), ext_mid[k, 0] if single else ext_mid[k])
            r = depth + k
            hist["x_m"][r], hist["dx_m"][r], hist["f_h"][r], hist["w_m"][r] = xm, vm, fh, cm.wave
            # the slave: the master's sample of d periods ago (this one's when d = 0)
            at = from_master + k * n
            md = MasterArrays(flat["x_m"].take(at), flat["dx_m"].take(at), flat["f_h"].take(at), flat["w_m"].take(at))
            acc = (s.actuator + 0.0 - s.B * s.v - s.K * s.x) / s.M
            f_e = env_m * acc + env_b * s.v + env_k * s.x
            if noise_s is not None:
                f_e = np.where(noisy_m, f_e + noise_s[k], f_e)
            xs, vs, fe = s.read(f_e)
            cs = slave_law.step(xs, vs, fe, md)
            u_law = _clamp(cs.u_n, s.neg_limit_n, s.limit_n)
            s.write(1.0 * u_law + 0.0 * (hold_damping * vs), 0.0)  # the safe hold, tracking (weight 1)
            hist["x_s"][r], hist["dx_s"][r], hist["f_e"][r], hist["w_s"][r] = xs, vs, fe, cs.wave
            cols["u_m"][k], cols["u_s"][k], cols["s_m"][k], cols["s_s"][k] = cm.u_n, cs.u_n, cm.s, cs.s
            if k % 256 == 255:
                block = slice(r - 255, r + 1)
                ok = (np.abs(hist["x_m"][block]) < 1e3) & (np.abs(hist["x_s"][block]) < 1e3)
                done |= ~ok.all(axis=0)
                if done.all():
                    ran = k + 1
                    break
    # case-major copies, so that each case's columns are contiguous
    hist = {name: np.ascontiguousarray(a[: depth + ran].T) for name, a in hist.items() if name[0] != "w"}
    cols = {name: np.ascontiguousarray(a[:ran].T) for name, a in cols.items()}
    return [_metrics(sc, i, hist, cols, depth, int(d[i]), int(d_master[i]), ran, dt, ideal)
            for i, sc in enumerate(scenarios)]  # fmt: skip


def _metrics(
    sc: Scenario, i: int, hist: dict[str, np.ndarray], cols: dict[str, np.ndarray], depth: int, d: int,
    d_master: int, ran: int, dt: float, ideal: bool,
) -> dict[str, Any] | None:  # fmt: skip
    """Case i's metrics from its columns (cut where the scalar engine stops), or None to rerun it."""
    x_m, x_s = hist["x_m"][i, depth : depth + ran], hist["x_s"][i, depth : depth + ran]
    bad = np.flatnonzero(~((np.abs(x_m) < 1e3) & (np.abs(x_s) < 1e3)))
    length, reason = (int(bad[0]) + 1, DIVERGED) if bad.size else (ran, None)
    trace: dict[str, np.ndarray] = {"t": np.arange(length) * dt}
    for name in ("x_m", "dx_m", "f_h", "x_s", "dx_s", "f_e"):
        trace[name] = hist[name][i, depth : depth + length].copy()
    for name in ("u_m", "u_s", "s_m", "s_s"):
        trace[name] = cols[name][i, :length].copy()
    x_md = hist["x_m"][i, depth - d : depth - d + length]
    f_hd = hist["f_h"][i, depth - d : depth - d + length]
    x_sd = hist["x_s"][i, depth - d_master : depth - d_master + length]
    f_ed = hist["f_e"][i, depth - d_master : depth - d_master + length]
    trace["e_p"] = x_md - trace["x_s"]
    trace["e_f"] = f_hd - trace["f_e"]
    trace["x_m_delayed"], trace["f_h_delayed"] = x_md.copy(), f_hd.copy()
    trace["x_s_delayed"], trace["f_e_delayed"] = x_sd.copy(), f_ed.copy()
    if not all(np.isfinite(trace[c]).all() for c in ("x_m", "dx_m", "f_h", "x_s", "dx_s", "f_e", "u_m", "u_s",
                                                    "s_m", "s_s")):  # fmt: skip
        return None  # the scalar engine may have raised (round(nan), a non-finite paper command): rerun
    if not ideal:  # a count at the drive's range: the world's value may have been infinite (round raises)
        for name, drive in (("x_m", sc.master_drive), ("dx_m", sc.master_drive), ("x_s", sc.slave_drive),
                            ("dx_s", sc.slave_drive)):  # fmt: skip
            if np.any(np.abs(trace[name]) >= I32_MAX / drive.increments_per_m):
                return None
    trace["hold_weight"] = np.ones(length)
    trace["passivity_j"] = channel_energy(trace["t"], trace["f_h"], trace["dx_m"], trace["f_e"], trace["dx_s"])
    return compute_metrics(sc, trace, reason)
