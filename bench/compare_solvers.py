"""The paper's closed loop in three general DDE solvers, against delaytrack's core.

The system (docs/numerics.md, "The model"; scenarios/paper.toml: h = 0.12 s, n = 3, λ = 4,
k = (1, 5, 2), 60 s, initial "zero", error "paper") has 12 states: the
body-frame plant ξr = (xr, yr, θ) (5) driven by ``u(t − h)`` and the chain
ŵ1..ŵ3 (10)–(12) driven by ``u(t − (n−j)h̄)`` and ``ŵj(t − h̄)``. The command
``u(s) = law(ŵn(s), ξd(s + h))`` (37) is zero for s < 0, so the inputs jump at
t = 0, h̄, 2h̄ and h. Each solver is told so:

* jitcdde: a 13th state g, g' = 0, whose explicit past is 0 before t = 0 and 1
  at t = 0 (anchors 1e-9 s apart); every delayed command is multiplied by
  g(t − τ), and ``step_on_discontinuities`` puts steps on t = h̄, 2h̄, h.
* solve_ivp (DOP853): the method of steps, one call per interval
  [k h̄, (k+1) h̄] (the jumps all fall on those ends), the past kept by hand
  as the list of each interval's dense output.
* ddeint: its documented API, ``ddeint(func, g, tt)``, on a uniform grid tt
  that holds every jump (the jump is an ``if s < 0`` in func).

Accuracy is the max-norm of the end state (all 12 numbers at t = 60 s)
against a fine run of the core (RK4, Δ = 1e-4 s); the tightest solve_ivp run
is an independent check of that reference. Each solver's settings are
tightened from coarse to fine; the first setting within 1e-6 is the matched
one, timed ``--repeat`` times (median) in a fresh process whose peak RSS over
its post-import baseline is the memory figure. ddeint's past is a linear
interpolant rebuilt on every grid point (O(N²) work) and its func sees the
state only at the last grid point, so its error falls as O(Δ): it cannot
reach 1e-6 in this bench's time and is reported at its finest grid, said so.

Writes bench/results/solvers.{md,json}, bench/results/work_precision.png and
docs/work_precision.png.

    .venv/bin/python bench/compare_solvers.py [--repeat 5] [--budget 480]
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "bench" / "results"
TARGET = 1e-6

# Ladders, coarse to fine.
CORE_STEPS = [0.04, 0.02, 0.01, 0.005, 0.002, 0.001]
IVP_TOLS = [1e-3, 1e-6, 1e-9, 1e-12]
JIT_TOLS = [1e-6, 1e-7, 1e-8, 1e-9, 1e-10, 1e-11]
DDEINT_STEPS = [0.04, 0.02, 0.01, 0.005, 0.0025]


# --- the model, written once for the Python solvers ---------------------------------


class Model:
    """The paper's scenario as plain numbers, and the law (37) on scalars."""

    def __init__(self) -> None:
        from delaytrack import load_scenario

        s = load_scenario(ROOT / "scenarios" / "paper.toml")
        assert s.predictor == "subpredictor" and s.initial == "zero" and s.error == "paper"
        self.scenario = s
        self.h = s.delay
        self.n = s.stages
        self.hbar = s.delay / s.stages
        self.lam = [s.predictor_gains[0]] * s.stages if len(s.predictor_gains) == 1 else list(s.predictor_gains)
        self.k = s.controller_gains
        self.A, self.B, self.p = s.reference.A, s.reference.B, s.reference.p
        self.T = s.duration
        x, y, th = s.initial_pose
        # ξr(0) from (4); ŵj(0) = 0 ("zero").
        self.y0 = np.array([math.cos(th) * x + math.sin(th) * y, -math.sin(th) * x + math.cos(th) * y, th] + [0.0] * (3 * s.stages))

    def law(self, w1: float, w2: float, w3: float, s: float, m=math) -> tuple[float, float]:
        """u(s) = (v, ω) for the prediction ŵn(s), aimed at ξd(s + h)."""
        A, B, p = self.A, self.B, self.p
        tau = s + self.h
        s1, c1 = m.sin(p * tau), m.cos(p * tau)
        s2, c2 = m.sin(2 * p * tau), m.cos(2 * p * tau)
        xd, yd = A * c1, B * s2
        dx, dy = -A * p * s1, 2 * B * p * c2
        ddx, ddy = -A * p * p * c1, -4 * B * p * p * s2
        vd = m.sqrt(dx * dx + dy * dy)
        c, sn = dx / vd, dy / vd
        thd = m.atan2(dy, dx)
        wd = (dx * ddy - dy * ddx) / (vd * vd)
        e1 = c * xd + sn * yd - w1
        e2 = -sn * xd + c * yd - w2
        d = thd - w3
        e3 = m.atan2(m.sin(d), m.cos(d))  # wrap into (−π, π]
        k1, k2, k3 = self.k
        v = vd * m.cos(e3) + k1 * e1
        om = wd + k2 * vd * (m.sin(e3) / e3) * e2 + k3 * e3
        return v, om

    def rhs(self, t: float, y, past) -> list[float]:
        """ẏ at t; ``past(s, L)`` is the state at s = t − L h̄, or None
        where that lies before t = 0 (where u = 0 and ŵ = ŵ(0))."""
        n, hb = self.n, self.hbar
        u = [None] * (n + 1)  # u[L] = u(t − L h̄)
        wd = None
        for L in range(n + 1):
            s = t - L * hb
            z = y if L == 0 else past(s, L)
            if L == 1:
                wd = z
            u[L] = (0.0, 0.0) if z is None else self.law(z[3 * n], z[3 * n + 1], z[3 * n + 2], s)
        if wd is None:
            wd = self.y0
        v, om = u[n]
        out = [v + om * y[1], -om * y[0], om]
        r = (y[0], y[1], y[2])
        for j in range(1, n + 1):
            vj, oj = u[n - j]
            i = 3 * j
            l1, l2, l3 = self.lam[j - 1]
            out += [
                vj + oj * y[i + 1] + l1 * (r[0] - wd[i]),
                -oj * y[i] + l2 * (r[1] - wd[i + 1]),
                oj + l3 * (r[2] - wd[i + 2]),
            ]
            r = (y[i], y[i + 1], y[i + 2])
        return out


#: What the bench compares of a core run, and so all it records.
END_FIELDS = ("body", "stage_states")


def core_end(step: float) -> np.ndarray:
    """End state (ξr, ŵ1..ŵn) of the core at RK4 step ``step``."""
    from delaytrack import load_scenario, simulate

    s = load_scenario(ROOT / "scenarios" / "paper.toml").with_(step=step)
    return end_state(simulate(s, record=END_FIELDS))


def end_state(result) -> np.ndarray:
    """The compared end state (ξr, ŵ1..ŵn) of a core run."""
    return np.concatenate([result.body[-1], result.stage_states[-1]])


# --- the solvers --------------------------------------------------------------------


class CoreSolver:
    name = "delaytrack"
    settings = CORE_STEPS
    label = "RK4 step Δ (s)"

    def __init__(self, model: Model) -> None:
        from delaytrack import simulate

        self.simulate = simulate
        # The scenarios are built (and validated) once, outside the timed runs.
        self.configs = {step: model.scenario.with_(step=step) for step in self.settings}

    def run(self, step: float, record=END_FIELDS) -> np.ndarray:
        """``delaytrack.simulate``, the public call, keeping what is compared
        (``record=None``: every field, as a plain ``simulate(s)``)."""
        result = self.simulate(self.configs[step], record=record)
        return end_state(result)


class IvpSolver:
    name = "solve_ivp"
    settings = IVP_TOLS
    label = "DOP853 rtol = atol"

    def __init__(self, model: Model) -> None:
        from scipy.integrate import solve_ivp

        self.m = model
        self.solve_ivp = solve_ivp

    def run(self, tol: float) -> np.ndarray:
        m = self.m
        segs = []  # segs[k]: dense output on [k h̄, (k+1) h̄]
        hb = m.hbar
        count = round(m.T / hb)
        state = [None]

        def past(s: float, lag: int):
            # On segment k, a lag of L h̄ reads segment k − L, ends
            # included (so a jump at a segment end is seen from its left).
            k = state[0] - lag
            return segs[k](s) if k >= 0 else None

        y = m.y0
        for k in range(count):
            state[0] = k
            sol = self.solve_ivp(
                lambda t, y: m.rhs(t, y, past),
                (k * hb, (k + 1) * hb),
                y,
                method="DOP853",
                rtol=tol,
                atol=tol,
                dense_output=True,
            )
            if not sol.success:
                raise RuntimeError(sol.message)
            segs.append(sol.sol)
            y = sol.y[:, -1]
        return np.asarray(y)


class DdeintSolver:
    name = "ddeint"
    settings = DDEINT_STEPS
    label = "grid step of tt (s)"

    def __init__(self, model: Model) -> None:
        from ddeint import ddeint

        self.m = model
        self.ddeint = ddeint

    def run(self, dt: float) -> np.ndarray:
        m = self.m
        y0 = m.y0

        def func(Y, t):
            return np.array(m.rhs(t, Y(t), lambda s, lag: Y(s) if s >= 0 else None))

        tt = np.linspace(0.0, m.T, round(m.T / dt) + 1)
        return self.ddeint(func, lambda t: y0, tt)[-1]


class JitcddeSolver:
    name = "jitcdde"
    settings = JIT_TOLS
    label = "rtol = atol"

    def __init__(self, model: Model) -> None:
        import symengine as se
        from jitcdde import jitcdde, t, y

        self.m = m = model
        n, hb = m.n, m.hbar
        g = 3 + 3 * n  # the gate's index

        def u(lag: int):
            if lag == 0:
                return m.law(y(3 * n), y(3 * n + 1), y(3 * n + 2), t, m=se)
            s = t - lag * hb
            v, om = m.law(y(3 * n, s), y(3 * n + 1, s), y(3 * n + 2, s), s, m=se)
            return v * y(g, s), om * y(g, s)

        us = [u(L) for L in range(n + 1)]
        v, om = us[n]
        f = [v + om * y(1), -om * y(0), om]
        r = (y(0), y(1), y(2))
        for j in range(1, n + 1):
            vj, oj = us[n - j]
            i = 3 * j
            l1, l2, l3 = m.lam[j - 1]
            f += [
                vj + oj * y(i + 1) + l1 * (r[0] - y(i, t - hb)),
                -oj * y(i) + l2 * (r[1] - y(i + 1, t - hb)),
                oj + l3 * (r[2] - y(i + 2, t - hb)),
            ]
            r = (y(i), y(i + 1), y(i + 2))
        f.append(se.sympify(0))
        t0 = time.perf_counter()
        self.dde = jitcdde(f, max_delay=m.h, verbose=False)
        # setuptools, which builds the module, must not see this
        # repository's pyproject.toml: compile from a scratch directory.
        here = os.getcwd()
        self._tmp = tempfile.TemporaryDirectory()
        os.chdir(self._tmp.name)
        try:
            self.dde.compile_C(omp=False, verbose=False)
        finally:
            os.chdir(here)
        self.compile_s = time.perf_counter() - t0
        self.g = g

    def run(self, tol: float) -> np.ndarray:
        m, dde = self.m, self.dde
        dde.purge_past()
        off = np.append(m.y0, 0.0)
        on = np.append(m.y0, 1.0)
        zero = np.zeros(len(off))
        dde.add_past_point(-m.h - 1.0, off, zero)
        dde.add_past_point(-1e-9, off, zero)
        dde.add_past_point(0.0, on, zero)
        dde.set_integration_parameters(atol=tol, rtol=tol, first_step=1e-3, max_step=m.hbar, min_step=1e-12)
        dde.step_on_discontinuities(propagations=1)
        return np.asarray(dde.integrate(m.T))[: len(m.y0)]


SOLVERS = {c.name: c for c in (CoreSolver, JitcddeSolver, IvpSolver, DdeintSolver)}


# --- the worker: one solver, one process --------------------------------------------


def rss_mib(field: str = "VmRSS") -> float:
    """This process's resident set (or, with "VmHWM", its peak), MiB.

    /proc rather than getrusage: ru_maxrss survives exec, so a worker would
    inherit its parent's peak."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(field + ":"):
                return int(line.split()[1]) / 1024
    return float("nan")


def reset_peak() -> None:
    """Resets VmHWM to the current RSS where the kernel allows it."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
    except OSError:
        pass


def worker(name: str, reference: list[float], repeat: int, budget: float) -> dict:
    ref = np.array(reference)
    model = Model()
    solver = SOLVERS[name](model)
    out: dict = {"solver": name, "label": solver.label, "ladder": [], "compile_s": getattr(solver, "compile_s", None)}
    if name != "ddeint":  # (ddeint's coarsest run alone takes seconds)
        solver.run(solver.settings[0])  # warm-up (imports, caches, first-call costs)
    base_rss = rss_mib()
    reset_peak()
    start = time.perf_counter()
    matched = None
    for setting in solver.settings:
        t0 = time.perf_counter()
        end = solver.run(setting)
        el = time.perf_counter() - t0
        err = float(np.max(np.abs(end - ref)))
        out["ladder"].append({"setting": setting, "time_s": el, "error": err})
        print(f"  {name:10s} {solver.label} {setting:g}: error {err:.2e}, {el:.4f} s", file=sys.stderr, flush=True)
        if matched is None and err <= TARGET:
            matched = setting
            times = [el]
            reps = repeat if el * repeat < budget / 3 else max(1, min(repeat, int(budget / 3 / max(el, 1e-9))))
            for _ in range(reps - 1):
                t0 = time.perf_counter()
                solver.run(setting)
                times.append(time.perf_counter() - t0)
            out.update(
                matched=setting,
                matched_error=err,
                times=times,
                median_s=statistics.median(times),
                peak_rss_over_baseline_mib=rss_mib("VmHWM") - base_rss,
            )
        spent = time.perf_counter() - start
        # Stop once the next (finer, slower) setting would not fit.
        if spent + 3 * el > budget:
            if setting != solver.settings[-1]:
                out["cut_at"] = setting
            break
    if name == "jitcdde":
        # Also at the tolerance that names the target, whatever error it
        # reaches: the setting a user would pick without the ladder.
        times = []
        for _ in range(repeat):
            t0 = time.perf_counter()
            end = solver.run(TARGET)
            times.append(time.perf_counter() - t0)
        out["at_target_tolerance"] = {
            "setting": TARGET,
            "error": float(np.max(np.abs(end - ref))),
            "median_s": statistics.median(times),
            "times": times,
        }
    if matched is None:
        last = out["ladder"][-1]
        out.update(
            matched=None,
            finest=last["setting"],
            finest_error=last["error"],
            times=[last["time_s"]],
            median_s=last["time_s"],
            peak_rss_over_baseline_mib=rss_mib("VmHWM") - base_rss,
        )
    return out


def pair_worker(jit_matched: float, rounds: int, block: int = 5) -> dict:
    """delaytrack and jitcdde alternately in one process.

    The runs: the core at Δ = h̄ recording only the compared states, the
    core recording every field, jitcdde at rtol = atol = 1e-6 and jitcdde
    at its matched setting. Each round runs each of them ``block`` times in
    a row, in another order each round. The first run of a block follows
    another solver and is timed apart ("after a switch"): right after
    jitcdde a core run is slower than in its own block. The others are the
    steady figure; the ratios of their medians are the bench's headline,
    free of the host's drift between processes.
    """
    model = Model()
    core, jit = CoreSolver(model), JitcddeSolver(model)
    step = model.hbar
    runs = {
        "core_end_state": lambda: core.run(step),
        "core_every_field": lambda: core.run(step, record=None),
        "jitcdde_1e-6": lambda: jit.run(TARGET),
        "jitcdde_matched": lambda: jit.run(jit_matched),
    }
    for run in runs.values():  # warm-up
        run()
    steady: dict[str, list[float]] = {name: [] for name in runs}
    switch: dict[str, list[float]] = {name: [] for name in runs}
    orders = list(itertools.permutations(runs))
    for r in range(rounds):
        for name in orders[r % len(orders)]:
            for k in range(block):
                t0 = time.perf_counter()
                runs[name]()
                (switch if k == 0 else steady)[name].append(time.perf_counter() - t0)
    return {
        "step": step,
        "rounds": rounds,
        "block": block,
        "jitcdde_matched": jit_matched,
        "median_s": {k: statistics.median(v) for k, v in steady.items()},
        "min_s": {k: min(v) for k, v in steady.items()},
        "after_switch_median_s": {k: statistics.median(v) for k, v in switch.items()},
    }


# --- the driver ---------------------------------------------------------------------


def plot(results: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    marks = {"delaytrack": "o-", "jitcdde": "s-", "solve_ivp": "^-", "ddeint": "v-"}
    for name, r in results.items():
        lad = r["ladder"]
        ax.loglog([x["time_s"] for x in lad], [max(x["error"], 1e-16) for x in lad], marks[name], label=f"{name} ({r['label']})")
    ax.axhline(TARGET, color="grey", lw=0.8, ls="--")
    ax.text(ax.get_xlim()[0] * 1.2, TARGET * 1.3, "1e-6 target", color="grey", fontsize=8)
    ax.set_xlabel("wall time of one 60 s run (s)")
    ax.set_ylabel("end-state error, max norm")
    ax.set_title("Paper closed loop (h = 0.12 s, n = 3): work against precision")
    ax.legend(fontsize=7)
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5, help="timed runs at the matched setting (median)")
    ap.add_argument("--budget", type=float, default=150.0, help="seconds per solver (ddeint is cut to fit)")
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    ap.add_argument("--reference", help=argparse.SUPPRESS)
    ap.add_argument("--rounds", type=int, default=24, help="alternating rounds of the same-process comparison")
    ap.add_argument("--jit-matched", type=float, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker == "pair":
        print(json.dumps(pair_worker(args.jit_matched, args.rounds)))
        return
    if args.worker:
        print(json.dumps(worker(args.worker, json.loads(args.reference), args.repeat, args.budget)))
        return

    t0 = time.perf_counter()
    ref = core_end(1e-4)
    print(f"reference: core RK4 at Δ = 1e-4 s ({time.perf_counter() - t0:.2f} s)", file=sys.stderr)
    results = {}
    # Every worker on the same CPU: on a shared VM one virtual CPU can run a
    # good deal slower than another (here vCPU 1 ran the core's run 1.5x
    # slower than vCPU 0), and a ratio should compare like with like.
    cpu = min(os.sched_getaffinity(0))
    for name in SOLVERS:
        budget = args.budget if name != "delaytrack" else 30.0
        proc = subprocess.run(
            [
                sys.executable,
                __file__,
                "--worker",
                name,
                "--reference",
                json.dumps(ref.tolist()),
                "--repeat",
                str(args.repeat),
                "--budget",
                str(budget),
            ],
            capture_output=True,
            text=True,
            preexec_fn=lambda: os.sched_setaffinity(0, {cpu}),
        )
        sys.stderr.write(
            proc.stderr[-4000:] if proc.returncode else "".join(line + "\n" for line in proc.stderr.splitlines() if line.startswith("  "))
        )
        if proc.returncode:
            raise SystemExit(f"{name} worker failed")
        results[name] = json.loads(proc.stdout.strip().splitlines()[-1])

    core, jit = results["delaytrack"], results["jitcdde"]
    proc = subprocess.run(
        [sys.executable, __file__, "--worker", "pair", "--jit-matched", repr(jit["matched"]), "--rounds", str(args.rounds)],
        capture_output=True,
        text=True,
        preexec_fn=lambda: os.sched_setaffinity(0, {cpu}),
    )
    if proc.returncode:
        sys.stderr.write(proc.stderr[-4000:])
        raise SystemExit("same-process worker failed")
    pair = json.loads(proc.stdout.strip().splitlines()[-1])
    pm = pair["median_s"]
    pair["ratios"] = {
        f"{j} / {c}": pm[j] / pm[c] for j in ("jitcdde_1e-6", "jitcdde_matched") for c in ("core_end_state", "core_every_field")
    }
    summary = {
        "delaytrack_s": core["median_s"],
        "jitcdde_s": jit["median_s"],
        "jitcdde_compile_s": jit["compile_s"],
        "ddeint_s": results["ddeint"]["median_s"],
        "solve_ivp_s": results["solve_ivp"]["median_s"],
        "speedup_vs_jitcdde": jit["median_s"] / core["median_s"],
        "speedup_vs_jitcdde_at_1e-6": jit["at_target_tolerance"]["median_s"] / core["median_s"],
        "target_error": TARGET,
        "reference": "delaytrack core, RK4, step 1e-4 s",
        "independent_check_solve_ivp_error": min(x["error"] for x in results["solve_ivp"]["ladder"]),
        "ddeint_matched": results["ddeint"]["matched"] is not None,
        "repeat": args.repeat,
        "same_process": pair,
        "machine": f"{os.cpu_count()} CPUs, {os.uname().machine}; every solver pinned to CPU {cpu}",
        "solvers": results,
    }
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "solvers.json").write_text(json.dumps(summary, indent=2) + "\n")
    plot(results, RESULTS / "work_precision.png")
    (ROOT / "docs").mkdir(exist_ok=True)
    shutil.copyfile(RESULTS / "work_precision.png", ROOT / "docs" / "work_precision.png")

    lines = [
        "# The paper's closed loop: delaytrack against DDE solvers",
        "",
        "`.venv/bin/python bench/compare_solvers.py` (`make bench`); "
        f"{summary['machine']}. End-state error (max norm, all 12 states at t = 60 s) "
        "against the core at RK4 Δ = 1e-4 s; the tightest solve_ivp run agrees with that "
        f"reference to {summary['independent_check_solve_ivp_error']:.1e}.",
        "",
        "| solver | setting at matched accuracy | end-state error | wall time (median) | runs | peak RSS over baseline |",
        "|---|---|---|---|---|---|",
    ]
    for name, r in results.items():
        if r["matched"] is not None:
            setting, err, note = f"{r['label']} {r['matched']:g}", r["matched_error"], ""
        else:
            setting, err, note = (
                f"{r['label']} {r['finest']:g}",
                r["finest_error"],
                " (**not** within 1e-6: finest grid that fits the time budget)",
            )
        lines.append(
            f"| {name}{note} | {setting} | {err:.1e} | {r['median_s'] * 1e3:.2f} ms | {len(r['times'])} | "
            f"{r['peak_rss_over_baseline_mib']:.1f} MiB |"
        )
    lines += [
        "",
        f"jitcdde's symbolic set-up and C compilation: {jit['compile_s']:.2f} s (once; not in its run time).",
        f"Speed-up of delaytrack over jitcdde's integration at matched accuracy: **{summary['speedup_vs_jitcdde']:.0f}×**.",
        f"At jitcdde's rtol = atol = {TARGET:g} itself (end-state error {jit['at_target_tolerance']['error']:.1e},"
        f" {jit['at_target_tolerance']['median_s'] * 1e3:.2f} ms, median of {len(jit['at_target_tolerance']['times'])}):"
        f" **{summary['speedup_vs_jitcdde_at_1e-6']:.0f}×**.",
        "",
        f"In one process, alternately ({pair['rounds']} rounds of {pair['block']} runs of each, in every order;"
        f" Δ = h̄ = {pair['step']:g} s). A block's first run, after the other solver, is timed apart:",
        "",
        "| run | median | fastest | median after a switch | jitcdde 1e-6 over it | jitcdde matched over it |",
        "|---|---|---|---|---|---|",
    ]
    labels = {
        "core_end_state": "delaytrack.simulate, record = the 12 compared states",
        "core_every_field": "delaytrack.simulate, every field",
        "jitcdde_1e-6": "jitcdde, rtol = atol = 1e-6",
        "jitcdde_matched": f"jitcdde, rtol = atol = {pair['jitcdde_matched']:g}",
    }
    for name, label in labels.items():
        ratios = f"{pm['jitcdde_1e-6'] / pm[name]:.0f}× | {pm['jitcdde_matched'] / pm[name]:.0f}×" if name.startswith("core") else "|"
        lines.append(
            f"| {label} | {pm[name] * 1e3:.3f} ms | {pair['min_s'][name] * 1e3:.3f} ms | "
            f"{pair['after_switch_median_s'][name] * 1e3:.3f} ms | {ratios} |"
        )
    lines += [
        "",
        "Work-precision (every setting run once): ![work-precision](work_precision.png)",
        "",
        "| solver | setting | error | time (s) |",
        "|---|---|---|---|",
    ]
    for name, r in results.items():
        for x in r["ladder"]:
            lines.append(f"| {name} | {r['label']} {x['setting']:g} | {x['error']:.1e} | {x['time_s']:.4f} |")
        if "cut_at" in r:
            lines.append(f"| {name} | finer settings skipped to keep the bench in its time budget | | |")
    (RESULTS / "solvers.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines[: lines.index("Work-precision (every setting run once): ![work-precision](work_precision.png)")]))


if __name__ == "__main__":
    main()
