"""Which matmul kernels torch runs on this CPU: MKL's default dispatch, or its fast path (the vendor check
answered by ``dalewm/_mkl_vendor.c``).

torch's x86 wheels link MKL, whose sgemm leaves AVX-512 unused on CPUs whose vendor it does not
recognise (AMD): on an AVX-512 EPYC it ran at under half of what the override reaches, while on an
AVX2-only EPYC both paths run alike, which is why the choice is measured per machine. The override must be loaded
before torch, so ``import dalewm`` decides it (``activate()``), once per process, before anything imports
torch: every CLI command, Ray worker, test and benchmark of the project imports dalewm first.

``DALEWM_FAST_MATMUL`` chooses: ``auto`` (default) loads the override where a probe on this machine found
it faster and agreeing with the default path to float32 tolerance (the verdict is cached per CPU model,
torch version and override build; ``orchestrator numerics --probe`` runs it again), ``0`` never
loads it, ``1`` loads it without asking. ``path()`` names what this process runs, and every job records it:
``default`` or ``mkl-vendor-override``. The two paths agree to float32 rounding, not bit for bit, so the
same sweep gives the same numbers only on the same path.
"""

from __future__ import annotations

import ctypes
import hashlib
import importlib.machinery
import json
import os
import platform
import subprocess
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

ENV = "DALEWM_FAST_MATMUL"
DEFAULT, OVERRIDE = "default", "mkl-vendor-override"
MIN_SPEEDUP = 1.15            # the override is used only where a 1024^3 sgemm gains at least this much
_HERE = Path(__file__).resolve().parent


@dataclass(frozen=True)
class Verdict:
    """The probe's finding on one machine: both paths' sgemm rate and error against float64."""

    use: bool
    reason: str
    default_gflops: float = 0.0
    override_gflops: float = 0.0
    default_error: float = 0.0
    override_error: float = 0.0


_state: dict = {}
_CHILD = "import json, dalewm.numerics as n; print(json.dumps(n.probe_child()))"


def library() -> Path | None:
    """The compiled override (built by ``pip install`` from _mkl_vendor.c), or None where it was not built."""
    for suffix in importlib.machinery.EXTENSION_SUFFIXES:
        p = _HERE / f"_mkl_vendor{suffix}"
        if p.exists():
            return p
    return None


def cpu_vendor() -> str:
    return _cpuinfo().get("vendor_id") or platform.processor() or "unknown"


def _cpuinfo() -> dict[str, str]:
    """The first core's fields of /proc/cpuinfo (empty where there is none)."""
    info: dict[str, str] = {}
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if not line.strip():
                break
            key, _, value = line.partition(":")
            info[key.strip()] = value.strip()
    except OSError:
        pass
    return info


def _cpu_model() -> str:
    return _cpuinfo().get("model name") or platform.machine()


def _cpu_identity() -> str:
    """What tells two CPUs apart for the probe: a VM's model name may be as bare as "AMD EPYC" on cores with
    and without AVX-512, so the family, model, stepping and vector extensions count too."""
    info = _cpuinfo()
    isa = sorted(f for f in info.get("flags", "").split() if f.startswith(("avx", "fma", "amx")))
    return "|".join([_cpu_model(), info.get("cpu family", ""), info.get("model", ""), info.get("stepping", ""),
                     " ".join(isa)])


def _torch_version() -> str:
    from importlib import metadata

    try:
        return metadata.version("torch")
    except metadata.PackageNotFoundError:
        return "none"


def _cache_file() -> Path:
    root = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return root / "dalewm" / "numerics.json"


def _cache_key(lib: Path) -> str:
    st = lib.stat()
    raw = "|".join([_cpu_identity(), cpu_vendor(), platform.machine(), _torch_version(), sys.executable,
                    f"{st.st_size}:{int(st.st_mtime)}"])
    return hashlib.sha256(raw.encode()).hexdigest()[:16]


def _torch_loaded() -> bool:
    return "torch" in sys.modules


def _override_mapped() -> bool:
    """Whether this process has the override loaded (it may have been by someone else, e.g. LD_PRELOAD)."""
    try:
        return "_mkl_vendor" in Path("/proc/self/maps").read_text()
    except OSError:
        return OVERRIDE == _state.get("path")


def _load(lib: Path) -> None:
    ctypes.CDLL(str(lib), mode=ctypes.RTLD_GLOBAL)


def _mode() -> str | None:
    """auto, off or on from ``DALEWM_FAST_MATMUL``; None for a value that is none of them."""
    raw = os.environ.get(ENV, "auto").strip().lower()
    if raw in ("", "auto"):
        return "auto"
    if raw in ("0", "off", "false", "no", DEFAULT):
        return "off"
    if raw in ("1", "on", "true", "yes", OVERRIDE):
        return "on"
    return None


def check_setting() -> None:
    """Refuse a ``DALEWM_FAST_MATMUL`` that is not auto, 0 or 1 (the CLI's one line and exit 2; at import a
    bad value only falls back to the default path, since an import cannot exit cleanly)."""
    if _mode() is None:
        from dalewm.errors import InputError

        raise InputError(ENV, os.environ.get(ENV, ""), "must be auto, 0 or 1")


def activate() -> str:
    """Decide this process's matmul path (once) and load the override if it is chosen; the path's name."""
    if "path" in _state:
        return _state["path"]
    path, reason = DEFAULT, ""
    mode, lib = _mode(), library()
    if _torch_loaded():   # too late to choose: report what the process already runs
        path = OVERRIDE if _override_mapped() else DEFAULT
        reason = "torch was imported before dalewm"
    elif mode is None:
        reason = f"{ENV}={os.environ.get(ENV)!r} is not auto, 0 or 1"
    elif mode == "off":
        reason = f"{ENV}=0"
    elif platform.machine() not in ("x86_64", "AMD64"):
        reason = f"no MKL on {platform.machine()}"
    elif cpu_vendor() == "GenuineIntel":
        reason = "MKL already dispatches on Intel CPUs"
    elif lib is None:
        reason = "the override was not built (no C compiler at install time)"
    elif mode == "on":
        path, reason = OVERRIDE, f"{ENV}=1"
    else:
        verdict = verdict_for(lib)
        path, reason = (OVERRIDE if verdict.use else DEFAULT), verdict.reason
    if path == OVERRIDE and not _torch_loaded():
        _load(lib)
    _state.update(path=path, reason=reason)
    return path


def path() -> str:
    """The matmul path of this process (``default`` or ``mkl-vendor-override``); decides it if not yet."""
    return activate()


def describe() -> dict:
    """What ``path()`` chose and why: recorded with every job."""
    activate()
    return {"path": _state["path"], "reason": _state["reason"], "cpu": _cpu_model()}


def verdict_for(lib: Path, refresh: bool = False) -> Verdict:
    """The cached probe verdict for this machine, probing (once, under a lock) where there is none."""
    from filelock import FileLock

    cache, key = _cache_file(), _cache_key(lib)
    try:
        cache.parent.mkdir(parents=True, exist_ok=True)
        lock = FileLock(str(cache) + ".lock")
    except OSError:   # an unwritable home: probe without caching
        return probe()
    with lock:
        known = {}
        if cache.exists():
            try:
                known = json.loads(cache.read_text())
            except (OSError, ValueError):
                known = {}
        if key in known and not refresh:
            return Verdict(**known[key])
        verdict = probe()
        known[key] = asdict(verdict)
        tmp = cache.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(json.dumps(known, indent=1))
        os.replace(tmp, cache)
        return verdict


def probe(timeout_s: float = 120.0) -> Verdict:
    """Time a one-thread 1024^3 sgemm and measure its error against float64 on each path, each in a
    fresh process (the override can only be chosen before torch loads); the paths alternate twice and
    each keeps its best rate, so a burst of other load on the machine does not decide."""
    runs: dict[str, dict] = {}
    for mode in ("0", "1", "0", "1"):
        env = dict(os.environ, **{ENV: mode}, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
        try:
            out = subprocess.run([sys.executable, "-c", _CHILD], env=env,
                                 capture_output=True, text=True, timeout=timeout_s, check=True).stdout
            run = json.loads(out.strip().splitlines()[-1])
        except (OSError, subprocess.SubprocessError, ValueError, IndexError) as exc:
            return Verdict(False, f"probe failed ({type(exc).__name__}); default path")
        if mode not in runs or run["gflops"] > runs[mode]["gflops"]:
            runs[mode] = run
    d, o = runs["0"], runs["1"]
    common = dict(default_gflops=d["gflops"], override_gflops=o["gflops"], default_error=d["error"],
                  override_error=o["error"])
    if o["path"] != OVERRIDE:
        return Verdict(False, "the override did not load; default path", **common)
    if o["error"] > 4 * d["error"] + 1e-7:
        return Verdict(False, f"disagrees: sgemm error {o['error']:.2e} vs {d['error']:.2e} against float64",
                       **common)
    speedup = o["gflops"] / max(d["gflops"], 1e-9)
    if speedup < MIN_SPEEDUP:
        return Verdict(False, f"sgemm {speedup:.2f}x, under {MIN_SPEEDUP}x", **common)
    return Verdict(True, f"sgemm {speedup:.2f}x faster ({d['gflops']:.0f} -> {o['gflops']:.0f} GFLOP/s, "
                         f"one thread), same float32 error", **common)


def probe_child() -> dict:
    """One path's figures, printed by the probe's child process as one JSON line."""
    import torch

    torch.set_num_threads(1)
    g = torch.Generator().manual_seed(0)
    n = 1024
    a, b = torch.randn(n, n, generator=g), torch.randn(n, n, generator=g)
    exact = a.double() @ b.double()
    err = float(((a @ b).double() - exact).abs().max() / exact.abs().max())
    best = float("inf")
    for _ in range(5):   # this thread's CPU time: other load on the machine (an install, say) barely moves it
        t = time.thread_time()
        for _ in range(4):
            a @ b
        best = min(best, (time.thread_time() - t) / 4)
    return {"path": path(), "gflops": 2 * n ** 3 / best / 1e9, "error": err}
