"""``orchestrator numerics``: which matmul path this machine runs (``dalewm.numerics``), and why."""

from __future__ import annotations


def register(sub) -> None:
    p = sub.add_parser("numerics", help="the matmul path this machine runs (MKL default or its fast path)")
    p.add_argument("--probe", action="store_true",
                   help="time both paths again and replace the cached verdict (takes effect in new processes)")
    p.set_defaults(run=run)


def run(args) -> int:
    from dalewm import numerics

    if args.probe:
        lib = numerics.library()
        if lib is None:
            print("probe: the override was not built (no C compiler at install time)")
        else:
            v = numerics.verdict_for(lib, refresh=True)
            print(f"probe: {v.reason}; sgemm 1024^3 one thread: default {v.default_gflops:.1f} GFLOP/s, "
                  f"override {v.override_gflops:.1f} GFLOP/s; error against float64 {v.default_error:.1e} / "
                  f"{v.override_error:.1e}")
    d = numerics.describe()
    print(f"matmul path: {d['path']} ({d['reason']}; {d['cpu']})")
    return 0
