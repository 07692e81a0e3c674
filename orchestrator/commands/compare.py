"""``orchestrator compare --baseline V`` or ``--baseline-solver S``: paired statistics against a baseline.

``--baseline V`` pairs every variant with the baseline variant, per solver where a sweep has a grid of
them; ``--baseline-solver S`` pairs every solver with the baseline solver, per variant setting (and the
oracle), on the units of the same episodes (or pairs) and checkpoint. With two or more training seeds
the primary test is across seeds (per-seed means paired by seed, cluster bootstrap CI over training seed
and trajectory); with one it is per unit and says that it covers evaluation variation only. Holm's
correction runs across the whole printed table. Sweeps that share a store share jobs (a planners sweep
reuses its CPU experiment's CEM evaluations), and each sweep lists its results, so ``--sweep`` keeps one
sweep's rows and its own Holm family.
"""

from __future__ import annotations

from orchestrator.commands.sweep import DEFAULT_STORE


def register(sub) -> None:
    p = sub.add_parser("compare", help="paired tests of every variant against a baseline variant, or of every "
                                       "solver against a baseline solver (across training seeds when there "
                                       "are several; Holm across the table)")
    p.add_argument("--store", default=DEFAULT_STORE)
    baseline = p.add_mutually_exclusive_group(required=True)
    baseline.add_argument("--baseline", help="the variant every other variant is paired with (per solver)")
    baseline.add_argument("--baseline-solver", metavar="SOLVER",
                          help="the solver every other solver is paired with, per variant and for the oracle, "
                               "on the same episodes and checkpoint: a solver label of the store's rows "
                               "(the query's solver column, e.g. cem, icem, cem(goal_start))")
    p.add_argument("--metric", default=None)
    p.add_argument("--sweep", action="append", default=None,
                   help="only these sweeps' results (repeatable); Holm runs across what is printed")
    p.add_argument("--format", default="table", choices=("table", "json", "csv"))
    p.set_defaults(run=run)


def run(args) -> int:
    from dalewm.errors import InputError
    from dalewm.model.objective import VARIANT_NAMES
    from orchestrator import open_store
    from orchestrator.commands.query import check_metric, check_sweeps
    from orchestrator.query import arm_values, compare, compare_solvers, format_compare
    from orchestrator.read_model import read
    from orchestrator.store import ResultStore

    store = ResultStore(args.store)
    check_sweeps(store, args.sweep)
    if args.baseline_solver is not None:
        frame = open_store(args.store).frame()
        present = sorted({s for s in frame["solver"] if s is not None})
        if args.baseline_solver not in present:
            raise InputError("--baseline-solver", args.baseline_solver,
                             f"no results of this solver in the store; solvers there: {', '.join(present) or 'none'}")
        rows = compare_solvers(store, args.baseline_solver, args.metric, sweeps=args.sweep)
        if not rows and args.metric is not None:
            check_metric(frame, args.metric)
            planned = sorted(set(frame[frame["solver"].notna()]["metric"]))
            if args.metric not in planned:  # only metrics that depend on a solver are paired by solver
                raise InputError("--metric", args.metric, f"uses no solver; metrics measured per solver: "
                                                          f"{', '.join(planned)}")
        print(format_compare(rows, args.format))
        return 0
    if args.baseline not in VARIANT_NAMES:
        raise InputError("--baseline", args.baseline, f"unknown variant; known: {', '.join(VARIANT_NAMES)}")
    model = read(store)   # the sweeps and records, read once for the check and the tests
    present = sorted({arm.variant for arm in arm_values(model).values()})
    if args.baseline not in present:  # a valid name with no results would give a table of "no results"
        raise InputError("--baseline", args.baseline,
                         f"no results of this variant in the store; variants there: {', '.join(present) or 'none'}")
    rows = compare(model, args.baseline, args.metric, sweeps=args.sweep)
    if not rows and args.metric is not None:
        frame = open_store(args.store).frame()
        check_metric(frame[frame["train_seed"].notna()], args.metric)  # only trained arms are compared
    print(format_compare(rows, args.format))
    return 0
