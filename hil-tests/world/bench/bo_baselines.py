#!/usr/bin/env python3
"""sono-bo against scikit-optimize (gp_minimize's GP + EI) and BoTorch (SingleTaskGP + LogEI +
optimize_acqf), on the same objective, in one run (see run.sh).

1. One BO iteration (fit the GP with its hyperparameters, maximise the acquisition) at n = 10, 25
   and 50 observations in d = 3 (x, y, f), on the histories `sono-hil bench-bo iteration` wrote
   (n random poses with their q* on a phantom) and timed itself for sono-bo.
2. Sample efficiency: evaluations to first reach q* >= 0.9 maximising q* of the phantoms P0-P2
   directly (q* served by `sono-hil bench-bo qstar`, exact, no interpolation), N_max = 50.
   sono-bo's scans come from `sono-hil eval --quality truth` (same objective).

Everything single-threaded (torch.set_num_threads(1), BLAS threads 1), as sono-bo is.
"""

import argparse
import copy
import json
import math
import os
import statistics
import subprocess
import sys
import time
import warnings

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import numpy as np  # noqa: E402
import torch  # noqa: E402

warnings.filterwarnings("ignore")
torch.set_num_threads(1)

import skopt  # noqa: E402
from skopt.utils import cook_estimator  # noqa: E402
from botorch.acquisition import LogExpectedImprovement  # noqa: E402
from botorch.fit import fit_gpytorch_mll  # noqa: E402
from botorch.models import SingleTaskGP  # noqa: E402
from botorch.optim import optimize_acqf  # noqa: E402
from gpytorch.mlls import ExactMarginalLogLikelihood  # noqa: E402

LO = np.array([0.0, 0.0, 8.0])
HI = np.array([0.15, 0.15, 20.0])
DIMS = [(0.0, 0.15), (0.0, 0.15), (8.0, 20.0)]
TARGET = 0.9
XI = 0.1  # the paper's EI margin (sono-bo and skopt; BoTorch's LogEI has none)


class QStar:
    """q* of a phantom, from a `sono-hil bench-bo qstar` child process."""

    def __init__(self, sono_hil, phantom):
        self.p = subprocess.Popen(
            [sono_hil, "bench-bo", "qstar", "--phantom", phantom],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            bufsize=1,
        )

    def __call__(self, x):
        self.p.stdin.write(f"{float(x[0])!r} {float(x[1])!r} {float(x[2])!r}\n")
        self.p.stdin.flush()
        return float(self.p.stdout.readline())

    def close(self):
        self.p.stdin.close()
        self.p.wait()


def skopt_optimizer(seed, n_initial_points):
    """The optimiser gp_minimize builds (GP Matern-5/2 + noise, EI, lbfgs acquisition with 5
    restarts over 10000 points), with the paper's xi."""
    space = skopt.space.Space(DIMS)
    est = cook_estimator("GP", space=space, random_state=seed, noise="gaussian")
    return skopt.Optimizer(
        DIMS,
        est,
        n_initial_points=n_initial_points,
        acq_func="EI",
        acq_optimizer="lbfgs",
        random_state=seed,
        acq_func_kwargs={"xi": XI},
        acq_optimizer_kwargs={"n_points": 10000, "n_restarts_optimizer": 5, "n_jobs": 1},
    )


def botorch_next(x_unit, q):
    """One BoTorch iteration: fit SingleTaskGP (standardised outcome), maximise LogEI."""
    X = torch.tensor(x_unit, dtype=torch.float64)
    Y = torch.tensor(q, dtype=torch.float64).unsqueeze(-1)
    model = SingleTaskGP(X, Y)
    fit_gpytorch_mll(ExactMarginalLogLikelihood(model.likelihood, model))
    acq = LogExpectedImprovement(model, best_f=Y.max())
    bounds = torch.stack([torch.zeros(3), torch.ones(3)]).to(torch.float64)
    cand, _ = optimize_acqf(acq, bounds=bounds, q=1, num_restarts=10, raw_samples=512)
    return cand[0].numpy()


def time_iterations(history, reps):
    rows = []
    for n_str, obs in sorted(history.items(), key=lambda kv: int(kv[0])):
        n = int(n_str)
        obs = np.array(obs)
        X, q = obs[:, :3], obs[:, 3]
        # scikit-optimize: tell the first n - 1, time telling the n-th (fit + next point).
        base = skopt_optimizer(0, 1)
        base.tell([list(x) for x in X[:-1]], [-v for v in q[:-1]])
        ts = []
        for _ in range(reps):
            opt = copy.deepcopy(base)
            t0 = time.perf_counter()
            opt.tell(list(X[-1]), -q[-1])
            ts.append(1e3 * (time.perf_counter() - t0))
        rows.append({"optimizer": "scikit-optimize", "n": n, "median_ms": statistics.median(ts),
                     "min_ms": min(ts), "max_ms": max(ts), "reps": reps})
        xu = (X - LO) / (HI - LO)
        ts = []
        for r in range(reps):
            torch.manual_seed(r)
            t0 = time.perf_counter()
            botorch_next(xu, q)
            ts.append(1e3 * (time.perf_counter() - t0))
        rows.append({"optimizer": "BoTorch", "n": n, "median_ms": statistics.median(ts),
                     "min_ms": min(ts), "max_ms": max(ts), "reps": reps})
        print(f"  timed n = {n}", file=sys.stderr)
    return rows


def first_reach(qs):
    for i, v in enumerate(qs):
        if v >= TARGET:
            return i + 1
    return None


def skopt_scan(f, seed, max_evals):
    qs = []

    def obj(x):
        v = f(x)
        qs.append(v)
        return -v

    skopt.gp_minimize(obj, DIMS, n_calls=max_evals, acq_func="EI", xi=XI,
                      random_state=seed, callback=lambda r: qs[-1] >= TARGET)
    return qs


def botorch_scan(f, seed, max_evals, n_init=5):
    sobol = torch.quasirandom.SobolEngine(3, scramble=True, seed=seed)
    xs = [x.numpy() for x in sobol.draw(n_init, dtype=torch.float64)]
    qs = [f(LO + x * (HI - LO)) for x in xs]
    torch.manual_seed(seed)
    while len(qs) < max_evals and max(qs) < TARGET:
        x = botorch_next(np.array(xs), np.array(qs))
        xs.append(x)
        qs.append(f(LO + x * (HI - LO)))
    return qs


def sono_scans(sono_hil, phantom, prior, seeds, max_evals, demos):
    out = subprocess.run(
        [sono_hil, "eval", "--phantom", phantom, "--demos", demos, "--prior", prior,
         "--quality", "truth", "--vars", "xyf", "--max-evals", str(max_evals),
         "--seeds", str(seeds), "--json"],
        check=True, capture_output=True, text=True)
    return [r["evals_to_q90"] for r in json.loads(out.stdout)["runs"]]


def summarise(values):
    reached = [v for v in values if v is not None]
    key = sorted((v if v is not None else math.inf) for v in values)
    mid = len(key) // 2
    med = key[mid] if len(key) % 2 else 0.5 * (key[mid - 1] + key[mid])
    return med, len(reached), len(values), (statistics.mean(reached) if reached else None)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sono-hil", required=True)
    ap.add_argument("--sono-rows", required=True, help="JSON of `sono-hil bench-bo iteration`")
    ap.add_argument("--history", required=True)
    ap.add_argument("--phantoms", nargs="+", required=True)
    ap.add_argument("--demos", default="config/demos.csv")
    ap.add_argument("--reps", type=int, default=10)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--max-evals", type=int, default=50)
    ap.add_argument("--out", required=True, help="write all numbers here (JSON)")
    a = ap.parse_args()

    with open(a.history) as fh:
        history = json.load(fh)
    with open(a.sono_rows) as fh:
        rows = json.load(fh)["rows"]
    rows += time_iterations(history, a.reps)

    eff = {}
    for ph in a.phantoms:
        f = QStar(a.sono_hil, ph)
        name = os.path.splitext(os.path.basename(ph))[0]
        for prior in ("zero", "expert"):
            eff.setdefault(f"sono-bo ({prior} prior)", {})[name] = sono_scans(
                a.sono_hil, ph, prior, a.seeds, a.max_evals, a.demos)
        eff.setdefault("scikit-optimize", {})[name] = [
            first_reach(skopt_scan(f, s, a.max_evals)) for s in range(a.seeds)]
        eff.setdefault("BoTorch", {})[name] = [
            first_reach(botorch_scan(f, s, a.max_evals)) for s in range(a.seeds)]
        f.close()
        print(f"  sample efficiency on {name} done", file=sys.stderr)

    with open(a.out, "w") as fh:
        json.dump({"iteration": rows, "evals_to_q90": eff}, fh, indent=1)

    print("\nOne BO iteration (fit + acquisition maximisation), d = 3, single thread, median ms")
    names = ["sono-bo (expert prior)", "sono-bo (zero prior)", "scikit-optimize", "BoTorch"]
    sono = list(dict.fromkeys(r["optimizer"] for r in rows if r["optimizer"].startswith("sono-bo")))
    timed = sono + names[2:]
    sizes = sorted({r["n"] for r in rows})
    by = {(r["optimizer"], r["n"]): r["median_ms"] for r in rows}
    print(f"{'optimizer':<34}" + "".join(f"{'n = ' + str(n):>12}" for n in sizes))
    for nm in timed:
        print(f"{nm:<34}" + "".join(f"{by.get((nm, n), float('nan')):12.2f}" for n in sizes))
    for base in ("scikit-optimize", "BoTorch"):
        for nm in sono:
            print(f"speed-up {nm} vs {base:<16}" + "".join(
                f"{by[(base, n)] / by[(nm, n)]:11.1f}x" for n in sizes))

    print(f"\nEvaluations to first q* >= {TARGET} (maximising q*, (x, y, f), N_max = "
          f"{a.max_evals}, {a.seeds} seeds per phantom; never = over budget)")
    print(f"{'optimizer':<24}{'median':>8}{'reached':>10}{'mean (reached)':>16}   per phantom")
    for nm in names:
        allv = [v for ph in eff[nm].values() for v in ph]
        med, k, n, mean = summarise(allv)
        per = "  ".join(f"{p}: {','.join('-' if v is None else str(v) for v in vs)}"
                        for p, vs in eff[nm].items())
        mean_s = f"{mean:.1f}" if mean is not None else "-"
        med_s = f"{med:.0f}" if math.isfinite(med) else "never"
        print(f"{nm:<24}{med_s:>8}{f'{k}/{n}':>10}{mean_s:>16}   {per}")


if __name__ == "__main__":
    main()
