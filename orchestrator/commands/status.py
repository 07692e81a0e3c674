"""``orchestrator status``: every sweep of a store with its jobs pending / running / done / failed."""

from __future__ import annotations

import os
import time

from orchestrator.commands.sweep import DEFAULT_STORE


def register(sub) -> None:
    p = sub.add_parser("status", help="jobs of every sweep in the store, and what is running now")
    p.add_argument("--store", default=DEFAULT_STORE)
    p.set_defaults(run=run)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
        return True
    except (OSError, TypeError):
        return False


def run(args) -> int:
    from orchestrator.store import ResultStore

    store = ResultStore(args.store)
    records = store.records()
    live = store.read_status() or {}
    fresh = not live.get("final") and _alive(live.get("pid")) and time.time() - live.get("heartbeat_unix", 0) < 30
    running_now = live.get("running", {}) if fresh else {}
    waiting_now = live.get("waiting", {}) if fresh else {}
    sweeps = store.sweeps()
    if not sweeps:
        print(f"{store.location}: no sweeps yet")
        return 0
    for s in sweeps:
        counts = {"done": 0, "failed": 0, "running": 0, "waiting": 0, "pending": 0}
        failed = []
        for job in s["jobs"]:
            rec = records.get(job["id"])
            if job["id"] in running_now:
                counts["running"] += 1
            elif job["id"] in waiting_now and rec is None:
                counts["waiting"] += 1
            elif rec is None:
                counts["pending"] += 1
            else:
                counts[rec["state"]] += 1
                if rec["state"] == "failed":
                    failed.append((job["label"], (rec.get("error") or "").splitlines()[:1]))
        last = (s.get("runs") or [{}])[-1]
        ended = f"last run exit {last['exit_code']} at {last['finished']}" if "finished" in last else \
            ("running now" if running_now and live.get("sweep") == s["name"] else "last run did not finish")
        print(f"{s['name']} [{s['sweep_id']}]: {len(s['jobs'])} jobs: "
              + ", ".join(f"{n} {k}" for k, n in counts.items()) + f"; {ended}")
        for label, err in failed:
            print(f"  failed: {label}: {err[0] if err else ''}")
        if live.get("sweep") == s["name"]:
            for r in running_now.values():
                print(f"  running: {r['label']}: {r.get('progress') or r['kind']} ({r['elapsed_s']:.0f}s)")
            for r in waiting_now.values():
                print(f"  waiting: {r['label']}: for {r['waiting_for']}")
    return 0
