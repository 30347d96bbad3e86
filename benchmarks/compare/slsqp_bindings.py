#!/usr/bin/python3
"""The paper's SLSQP weight search against dse's, on trained policies, through the Python bindings.

Builds the pipeline's objective once (dse/pipeline/few_shot_experiment.hpp, tools/few_shot):

    f(w) = MMD^2_u-FK( 50 rollouts of sum_i w_i member_i (DDIM 10 trailing steps, x0 clip +-4,
                       noise tape seed 10 * seed + 20, conditioned on the demos' starts), demos )

with the RQ kernel's gamma from the median heuristic over the demos' pairs, the demos of the novel
skill from dse.generate_demonstrations (seed 100 * seed + the skill's index in the paper's list),
the priors the pipeline composes for that skill and its cached few-shot policy (DSE: priors +
few-shot policy; vanilla: the priors). From the same starts (dse.weight_search_starts: the prior
start w_i ~ 1 / f(e_i), then Dirichlet(1) draws of the seed; the paper's 4) it runs

    slsqp-fd     scipy.optimize.minimize(method='SLSQP') on f.value, SciPy's default 2-point finite
                 differences, bounds [0, 1], sum(w) = 1, SciPy's defaults otherwise (the paper's)
    slsqp-exact  the same with jac = dse's exact adjoint gradient (value_and_gradient)
    dse          dse.search_weights (L-BFGS on the simplex, exact gradients, restarts), one start
                 at a time, with the pipeline's max_iterations 20

and prints a Markdown table per composition: wall time, evaluations (value and gradient calls apart
where they differ), the objective's own count, final MMD-FK, weights; and the best of each method.

Models come from the pipeline's cache (read only): the priors trained for `--prior-steps` steps
that share one normaliser, basis and schedule with the few-shot policy
fewshot-<skill>-<demos>-seed<seed>-*.dsepol; the few-shot policy's recorded data fingerprint is
checked against the demos generated here. Without a cached few-shot policy, --train-few-shot trains
one with the pipeline's options (1000 steps, seed 7000 + 100 * seed + demos), else only the vanilla
composition runs.

    PYTHONPATH=build/slsqp/python /usr/bin/python3 benchmarks/compare/slsqp_bindings.py \\
        [--cache out/cache] [--skill SpiralX] [--demos 5] [--seed 1] [--repeats 2]
"""

import argparse
import os
import pathlib
import platform
import statistics
import sys
import time
import zlib

PAPER_SKILLS = ["SpiralX", "Step", "OscX+LineXZ", "SMotion", "Spring"]  # tools/few_shot paperSkills()
NOISY_SKILLS = {"SMotion", "Spring"}
PRIOR_NAMES = ["LineX", "LineY", "LineZ", "CircleX", "CircleY", "CircleZ", "OscX", "OscY", "OscZ",
               "Line+X/+Y", "Line+X/-Y"]
BASE_PRIORS = PRIOR_NAMES[:9]  # PriorLibrary::baseNames()
SKILL_PRIORS = {"SpiralX": ["Line+X/+Y", "CircleX"]}
METHODS = ["slsqp-fd", "slsqp-exact", "dse"]


def parse_args(argv):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
                                     allow_abbrev=False)
    parser.add_argument("--cache", default=str(pathlib.Path(__file__).resolve().parents[2] / "out" / "cache"),
                        help="the pipeline's model cache, read only (default: out/cache of this checkout)")
    parser.add_argument("--skill", default="SpiralX", help="novel skill (default SpiralX; priors as tools/few_shot)")
    parser.add_argument("--demos", type=int, default=5, help="few-shot demonstrations (default 5)")
    parser.add_argument("--seed", type=int, default=1,
                        help="the pipeline's seed: demos 100*seed+skill, noise tape 10*seed+20, starts (default 1)")
    parser.add_argument("--prior-steps", type=int, default=6000,
                        help="training steps of the cached priors (default 6000)")
    parser.add_argument("--composition", choices=["dse", "vanilla", "both"], default="both",
                        help="DSE (priors + few-shot policy), vanilla (priors) or both (default)")
    parser.add_argument("--methods", default=",".join(METHODS), help=f"comma-separated subset of {','.join(METHODS)}")
    parser.add_argument("--starts", type=int, default=4, help="starts (default 4, the paper's)")
    parser.add_argument("--repeats", type=int, default=2, help="runs of every method and start (default 2)")
    parser.add_argument("--maxiter", type=int, default=100, help="SLSQP's maxiter (default 100, SciPy's)")
    parser.add_argument("--ftol", type=float, default=1e-6, help="SLSQP's ftol (default 1e-6, SciPy's)")
    parser.add_argument("--fd-step", type=float, default=None,
                        help="SLSQP's finite-difference step eps (default: SciPy's, sqrt(machine eps))")
    parser.add_argument("--max-iterations", type=int, default=20,
                        help="dse's max_iterations per solve (default 20, tools/few_shot)")
    parser.add_argument("--restarts", type=int, default=3, help="dse's restarts (default 3)")
    parser.add_argument("--rollouts", type=int, default=50, help="samples per evaluation (default 50)")
    parser.add_argument("--threads", type=int, default=1,
                        help="DSE_NUM_THREADS (default 1; results do not depend on it)")
    parser.add_argument("--train-few-shot", action="store_true",
                        help="train the few-shot policy (pipeline options) when the cache has none")
    parser.add_argument("--prior", action="append", default=None, metavar="PATH",
                        help="a prior .dsepol (repeatable; overrides the cache look-up)")
    parser.add_argument("--few-shot", default=None, metavar="PATH", help="the few-shot .dsepol (overrides the cache)")
    args = parser.parse_args(argv)
    args.methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    unknown = [m for m in args.methods if m not in METHODS]
    if unknown or not args.methods:
        parser.error(f"--methods: {unknown or 'none'} not in {METHODS}")
    for name in ("demos", "starts", "repeats", "maxiter", "max_iterations", "rollouts", "threads", "prior_steps"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be >= 1")
    if args.demos < 2:
        parser.error("--demos must be >= 2 (MMD^2_u needs two)")
    if args.restarts < 0 or args.seed < 0:
        parser.error("--restarts and --seed must be >= 0")
    if args.fd_step is not None and not args.fd_step > 0:
        parser.error("--fd-step must be > 0")
    return args


# ---------------------------------------------------------------------------------------------
# The cache: <label>-<hash>.config beside <label>-<hash>.dsepol (dse/pipeline/model_cache.hpp).

def read_config(path):
    config = {}
    for line in path.read_text().splitlines():
        key, sep, value = line.partition(" = ")
        if sep:
            config[key.strip()] = value.strip()
    return config


def shared_key(config):
    """What members of one composition must share: normaliser, basis (with its standardisation), schedule."""
    return tuple(config.get(k) for k in sorted(config) if k.startswith(("normalizer.", "basis", "coefficients",
                                                                         "schedule.")))


def cache_entries(cache):
    entries = []
    for config_path in sorted(cache.glob("*.config")):
        model = config_path.with_suffix(".dsepol")
        if model.exists():
            entries.append((model, read_config(config_path)))
    return entries


def find_models(args, entries):
    """(prior paths, few-shot path or None) for the skill from the cache."""
    priors = SKILL_PRIORS.get(args.skill, BASE_PRIORS)
    label = f"fewshot-{args.skill}-{args.demos}-seed{args.seed}-"
    few_shots = [(m, c) for m, c in entries if m.name.startswith(label) and "-fold" not in m.name
                 and c.get("seed") == str(7000 + 100 * args.seed + args.demos)]
    by_skill = {}
    for model, config in entries:
        if model.name.startswith("fewshot-") or config.get("steps") != str(args.prior_steps):
            continue
        by_skill.setdefault(config.get("data.skill"), []).append((model, config))
    keys = None
    for name in priors:
        found = {shared_key(c) for _, c in by_skill.get(name, [])}
        keys = found if keys is None else keys & found
    if not keys:
        sys.exit(f"the cache {args.cache} holds no set of {priors} trained for {args.prior_steps} steps that "
                 f"shares one normaliser and basis")
    with_few_shot = [k for k in keys if any(shared_key(c) == k for _, c in few_shots)]

    def newest(k):
        return max(m.stat().st_mtime for n in priors for m, c in by_skill[n] if shared_key(c) == k)

    key = max(with_few_shot or keys, key=newest)
    chosen = [max((m for m, c in by_skill[n] if shared_key(c) == key), key=lambda m: m.stat().st_mtime)
              for n in priors]
    few = [m for m, c in few_shots if shared_key(c) == key]
    return chosen, (max(few, key=lambda m: m.stat().st_mtime) if few else None)


def fingerprint(trajectories):
    """dse's dataFingerprint: count x horizon x dof : CRC-32 of the row-major float64 bytes."""
    import numpy as np
    x = np.ascontiguousarray(trajectories, dtype=np.float64)
    return f"{x.shape[0]}x{x.shape[1]}x{x.shape[2]}:{zlib.crc32(x.tobytes())}"


# ---------------------------------------------------------------------------------------------

class Counted:
    """f.value and f.value_and_gradient as SciPy's fun and jac, counting their calls."""

    def __init__(self, objective):
        self.f = objective
        self.values = 0
        self.gradients = 0

    def value(self, w):
        self.values += 1
        return self.f.value(w)

    def gradient(self, w):
        self.gradients += 1
        return self.f.value_and_gradient(w)[1]


def run_slsqp(scipy_optimize, np, f, w0, args, exact):
    n = f.num_weights
    counted = Counted(f)
    before = f.num_evaluations
    options = {"maxiter": args.maxiter, "ftol": args.ftol}
    if args.fd_step is not None and not exact:
        options["eps"] = args.fd_step
    start = time.perf_counter()
    r = scipy_optimize.minimize(counted.value, np.array(w0, dtype=np.float64), method="SLSQP",
                                jac=counted.gradient if exact else None, bounds=[(0.0, 1.0)] * n,
                                constraints=[{"type": "eq", "fun": lambda w: np.sum(w) - 1.0,
                                              "jac": lambda w: np.ones_like(w)}], options=options)
    seconds = time.perf_counter() - start
    return {"seconds": seconds, "values": counted.values, "gradients": counted.gradients if exact else 0,
            "objective": f.num_evaluations - before, "iterations": int(r.nit), "cost": float(r.fun),
            "weights": np.array(r.x), "message": f"{r.message} ({r.status}); last jac {fmt_g(r.jac)}"}


def run_dse(dse, np, f, w0, args):
    before = f.num_evaluations
    start = time.perf_counter()
    r = dse.search_weights(f, starts=1, restarts=args.restarts, max_iterations=args.max_iterations, seed=args.seed,
                           initial_weights=[np.array(w0, dtype=np.float64)])
    seconds = time.perf_counter() - start
    s = r.starts[0]
    return {"seconds": seconds, "values": None, "gradients": None, "objective": f.num_evaluations - before,
            "iterations": int(s.iterations), "cost": float(r.cost), "weights": np.array(r.weights),
            "message": s.termination}


def fmt_w(w):
    return "(" + ", ".join(f"{v:.4f}" for v in w) + ")"


def fmt_g(v):
    return "(" + ", ".join(f"{x:.3g}" for x in v) + ")"


def per_call_seconds(f, w, repeats=5):
    value, gradient = [], []
    for _ in range(repeats):
        t = time.perf_counter()
        f.value(w)
        value.append(time.perf_counter() - t)
        t = time.perf_counter()
        f.value_and_gradient(w)
        gradient.append(time.perf_counter() - t)
    return statistics.median(value), statistics.median(gradient)


def compare(dse, scipy_optimize, np, name, members, member_names, chain, demos, args):
    f = dse.ComposedMmdObjective(members, chain, demos, rollouts=args.rollouts, seed=10 * args.seed + 20,
                                 inference_steps=10, clip=4.0)
    n = f.num_weights
    print(f"\n## {name}: {n} members ({', '.join(member_names)})\n")
    start = time.perf_counter()
    starts = dse.weight_search_starts(f, starts=args.starts, seed=args.seed)
    start_seconds = time.perf_counter() - start
    print(f"gamma {f.gamma:.6g} 1/m^2 (median heuristic on the {demos.count} demos), {f.num_samples} rollouts; "
          f"the starts cost {f.num_evaluations} evaluations ({start_seconds:.1f} s), f(e_i) = "
          + ", ".join(f"{f.value(np.eye(n)[i]):.5g}" for i in range(n)))
    uniform = np.full(n, 1.0 / n)
    value_s, gradient_s = per_call_seconds(f, uniform)
    value, exact = f.value_and_gradient(uniform)
    central = {step: f.central_difference_gradient(uniform, step)[1] for step in (1e-3, 1e-4, 1e-5)}
    h = np.sqrt(np.finfo(float).eps)
    forward = np.array([(f.value(uniform + h * np.eye(n)[i]) - value) / h for i in range(n)])
    print(f"one value {value_s * 1e3:.0f} ms, one value_and_gradient {gradient_s * 1e3:.0f} ms (medians of 5; "
          f"ratio {gradient_s / value_s:.2f})")
    print(f"at uniform weights f = {value:.6g}; gradient exact {fmt_g(exact)}, central "
          + ", ".join(f"h={step:g} {fmt_g(g)}" for step, g in central.items()) + ", "
          f"SciPy's forward h={h:.2g} {fmt_g(forward)}")

    rows = []
    for repeat in range(args.repeats):
        for method in args.methods:
            for s, w0 in enumerate(starts):
                if method == "dse":
                    r = run_dse(dse, np, f, w0, args)
                else:
                    r = run_slsqp(scipy_optimize, np, f, w0, args, exact=method == "slsqp-exact")
                r.update(method=method, start=s, repeat=repeat, initial=f.value(w0))
                rows.append(r)
                print(f"  run {repeat} {method:11s} start {s}: f {r['initial']:.5g} -> {r['cost']:.5g}, "
                      f"{r['objective']} evaluations, {r['seconds']:.1f} s", file=sys.stderr, flush=True)

    print("\n| method | start | run | wall time [s] | value calls | gradient calls | objective's count | iterations "
          "| initial MMD-FK | final MMD-FK | weights | termination |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        values = "—" if r["values"] is None else str(r["values"])
        gradients = "—" if r["gradients"] is None else str(r["gradients"])
        print(f"| {r['method']} | {r['start']} {fmt_w(starts[r['start']])} | {r['repeat']} | {r['seconds']:.2f} | "
              f"{values} | {gradients} | {r['objective']} | {r['iterations']} | {r['initial']:.6g} | "
              f"{r['cost']:.6g} | {fmt_w(r['weights'])} (sum {r['weights'].sum():.6f}) | {r['message']} |")

    overall = min(r["cost"] for r in rows)
    print(f"\n| method | best final MMD-FK | best start | weights | wall time, all starts [s] (per run) "
          f"| objective evaluations, all starts | value / gradient calls | ms per evaluation (run 0) "
          f"| starts within 1e-4 of {overall:.6g} | same result every run |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for method in args.methods:
        mine = [r for r in rows if r["method"] == method]
        first = [r for r in mine if r["repeat"] == 0]
        best = min(first, key=lambda r: r["cost"])
        walls = [sum(r["seconds"] for r in mine if r["repeat"] == k) for k in range(args.repeats)]
        objective = sum(r["objective"] for r in first)
        split = ("—" if method == "dse" else
                 f"{sum(r['values'] for r in first)} / {sum(r['gradients'] for r in first)}")
        same = all(r["cost"] == o["cost"] and np.array_equal(r["weights"], o["weights"]) and
                   r["objective"] == o["objective"]
                   for r in mine for o in first if o["start"] == r["start"])
        near = sum(r["cost"] <= overall + 1e-4 for r in first)
        print(f"| {method} | {best['cost']:.6g} | {best['start']} | {fmt_w(best['weights'])} | "
              f"{' / '.join(f'{w:.1f}' for w in walls)} | {objective} | {split} | "
              f"{1e3 * walls[0] / max(objective, 1):.0f} | {near} of {len(first)} | {'yes' if same else 'NO'} |")
    return rows


def main(argv=None):
    args = parse_args(sys.argv[1:] if argv is None else argv)
    os.environ["DSE_NUM_THREADS"] = str(args.threads)
    import numpy as np
    import scipy
    import scipy.optimize
    import dse

    cache = pathlib.Path(args.cache)
    entries = cache_entries(cache) if cache.is_dir() else []
    chain = dse.Chain.fr3()
    skill_index = PAPER_SKILLS.index(args.skill) if args.skill in PAPER_SKILLS else 0
    noisy = args.skill in NOISY_SKILLS
    demo_options = {"joint_noise": 0.002, "timing_jitter": 0.15} if noisy else {}

    if args.prior:
        prior_paths, few_shot_path = [pathlib.Path(p) for p in args.prior], None
        prior_names = [p.stem for p in prior_paths]
    else:
        prior_paths, few_shot_path = find_models(args, entries)
        prior_names = SKILL_PRIORS.get(args.skill, BASE_PRIORS)
    if args.few_shot:
        few_shot_path = pathlib.Path(args.few_shot)
    configs = {m: c for m, c in entries}

    # The demos: the pipeline draws the largest count of the run and keeps the first --demos; the
    # few-shot policy's recorded fingerprint says which pool it saw.
    demo_seed = 100 * args.seed + skill_index
    wanted = configs.get(few_shot_path, {}).get("data.bytes") if few_shot_path else None
    demos, pool_used = None, None
    for pool in [args.demos] + [p for p in (15, 40) if p > args.demos]:
        candidate = dse.generate_demonstrations(chain, args.skill, pool, horizon=32, seed=demo_seed, **demo_options)
        candidate = candidate.select(list(range(args.demos)))
        if demos is None:
            demos, pool_used = candidate, pool
        if wanted and fingerprint(candidate.trajectories) == wanted:
            demos, pool_used = candidate, pool
            break
    matched = wanted is not None and fingerprint(demos.trajectories) == wanted

    priors = [dse.Policy.load(p) for p in prior_paths]
    few_shot, few_shot_note = None, ""
    if few_shot_path is not None:
        few_shot = dse.Policy.load(few_shot_path)
        few_shot_note = f"cache {few_shot_path.name}"
    elif args.train_few_shot:
        options = dse.TrainingOptions(steps=1000, seed=7000 + 100 * args.seed + args.demos)
        start = time.perf_counter()
        few_shot = dse.train_policy(demos, priors[0].normalizer, priors[0].basis, priors[0].schedule, options)
        few_shot_note = f"trained here, 1000 steps, seed {options.seed} ({time.perf_counter() - start:.0f} s)"

    print(f"# SLSQP (SciPy) vs dse's weight search on trained policies: {args.skill}, {args.demos} demos, "
          f"seed {args.seed}\n")
    print(f"python {platform.python_version()}, numpy {np.__version__}, scipy {scipy.__version__}, "
          f"dse {dse.__version__}, DSE_NUM_THREADS={args.threads}, {os.cpu_count()} CPUs, "
          f"load average {' '.join(f'{v:.1f}' for v in os.getloadavg())}")
    print(f"demos: dse.generate_demonstrations(fr3, {args.skill!r}, {pool_used}, seed={demo_seed}"
          f"{', noisy' if noisy else ''})[:{args.demos}], fingerprint {fingerprint(demos.trajectories)}"
          + (f" ({'matches' if matched else 'DIFFERS from'} the few-shot policy's {wanted})" if wanted else ""))
    print("models:")
    for name, path in zip(prior_names, prior_paths):
        c = configs.get(path, {})
        print(f"- prior {name}: {path} (steps {c.get('steps', '?')}, seed {c.get('seed', '?')}, "
              f"data {c.get('data.bytes', '?')})")
    if few_shot is not None:
        c = configs.get(few_shot_path, {})
        print(f"- few-shot policy: {few_shot_note}" + (f" (steps {c.get('steps')}, seed {c.get('seed')}, "
                                                        f"data {c.get('data.bytes')})" if c else ""))
    else:
        print("- few-shot policy: none in the cache (use --train-few-shot); only the vanilla composition runs")
    print(f"SLSQP: scipy.optimize.minimize(method='SLSQP', bounds [0, 1], sum(w) = 1, maxiter {args.maxiter}, "
          f"ftol {args.ftol:g}, finite-difference eps {args.fd_step if args.fd_step else 'SciPy default'}); "
          f"dse: search_weights(restarts {args.restarts}, max_iterations {args.max_iterations}, L-BFGS, exact "
          f"gradient), one start per call. Evaluations: 'value calls' are f alone, 'gradient calls' f and "
          f"df/dw by one adjoint pass; the objective's count adds both (dse's search does not split them).")

    compositions = []
    if args.composition in ("dse", "both"):
        if few_shot is None:
            print("\n(DSE composition skipped: no few-shot policy)")
        else:
            compositions.append(("DSE (priors + few-shot policy)", priors + [few_shot], prior_names + ["few-shot"]))
    if args.composition in ("vanilla", "both"):
        compositions.append(("Vanilla composition (priors)", priors, prior_names))
    for name, members, names in compositions:
        compare(dse, scipy.optimize, np, name, members, names, chain, demos, args)


if __name__ == "__main__":
    main()
