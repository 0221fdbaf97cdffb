#!/usr/bin/env python3
"""Checks the units' system call filters against what the services really call.

Runs a short HIL scan (world, controller, scorer, planner, ROS 2 bridge: the binaries of
target/release) in a private namespace with every service traced by strace, then compares each
service's system calls with what its unit's SystemCallFilter= lines allow (groups expanded by
`systemd-analyze syscall-filter`). A call outside the filter would fail with EPERM under systemd
(SystemCallErrorNumber=EPERM): the script lists each one with the service and exits 1.

    deploy/check-syscalls.py [--max-evals 3]

Needs strace and systemd-analyze (Debian: strace, systemd). Run from the repository root after
`cargo build --release --workspace`. Not a timing test: strace slows every call down.
"""

import argparse
import collections
import os
import re
import signal
import subprocess
import sys
import tempfile
import time

UNITS = {
    "sono-control": ["--rt", "best-effort"],
    "sono-scorer": [],
    "sono-planner": [],
    "sono-ros2-bridge": ["--domain-id", "231"],
}


def expand(group: str, cache: dict) -> set:
    if group in cache:
        return cache[group]
    out = subprocess.run(["systemd-analyze", "syscall-filter", group], capture_output=True, text=True, check=True).stdout
    names = set()
    for line in out.splitlines()[1:]:
        word = line.strip().split(" ")[0]
        if not word or word.startswith("#"):
            continue
        names |= expand(word, cache) if word.startswith("@") else {word}
    cache[group] = names
    return names


def allowed(unit_file: str, cache: dict) -> set:
    allow, deny = set(), set()
    for line in open(unit_file):
        if not line.startswith("SystemCallFilter="):
            continue
        value = line.split("=", 1)[1].strip()
        negate = value.startswith("~")
        items = value.lstrip("~").split()
        names = set()
        for item in items:
            names |= expand(item, cache) if item.startswith("@") else {item}
        (deny if negate else allow).update(names)
    return allow - deny


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--max-evals", default="3")
    args = ap.parse_args()
    root = os.getcwd()
    bin_dir = os.path.join(root, "target/release")
    work = tempfile.mkdtemp(prefix="sono-syscalls-")
    ns = f"sc{os.getpid()}"
    cfg = open("config/sono.toml").read()
    cfg = cfg.replace('namespace = "sono"', f'namespace = "{ns}"')
    cfg = cfg.replace('scan_log_dir = "/tmp/sono/scans"', f'scan_log_dir = "{work}/scans"')
    cfg = cfg.replace('fault_report_dir = "/tmp/sono/faults"', f'fault_report_dir = "{work}/faults"')
    config = os.path.join(work, "sono.toml")
    open(config, "w").write(cfg)
    procs = []
    logs = open(os.path.join(work, "processes.log"), "w")

    def spawn(cmd):
        p = subprocess.Popen(cmd, stdout=logs, stderr=logs)
        procs.append(p)
        return p

    spawn([f"{bin_dir}/sono-hil", "world", "--phantom", "hil-tests/phantoms/P1.toml", "--config", config])
    traced = {}
    for name, extra in UNITS.items():
        traced[name] = spawn(["strace", "-f", "-qq", "-o", f"{work}/{name}.trace",
                              f"{bin_dir}/{name}", "--config", config, *extra])
    ctl = [f"{bin_dir}/sonoctl", "--config", config]
    time.sleep(3)
    ok = True
    for step in (["enable"], ["scan", "start", "--max-evals", args.max_evals]):
        r = subprocess.run(ctl + step, capture_output=True, text=True, timeout=600)
        print(f"sonoctl {' '.join(step)}: exit {r.returncode}")
        ok &= r.returncode == 0
    # SIGTERM to each traced service itself (strace's child), controller first, then the world.
    for name in UNITS:
        for pid in children(traced[name].pid):
            os.kill(pid, signal.SIGTERM)
        traced[name].wait(timeout=60)
    procs[0].send_signal(signal.SIGTERM)
    procs[0].wait(timeout=30)
    cache = {}
    bad = 0
    for name in UNITS:
        calls = collections.Counter()
        for line in open(f"{work}/{name}.trace"):
            m = re.match(r"^\d+\s+([a-z0-9_]+)\(", line)
            if m:
                calls[m.group(1)] += 1
        permitted = allowed(f"deploy/systemd/{name}.service", cache)
        outside = sorted(c for c in calls if c not in permitted)
        print(f"{name}: {len(calls)} distinct system calls, {sum(calls.values())} calls; outside the unit's filter: {outside or 'none'}")
        bad += len(outside)
    # The namespace's files: every process has stopped, so what is left is iceoryx2's
    # per-namespace management segment.
    for f in os.listdir("/dev/shm"):
        if f.startswith(f"sono_{ns}_"):
            os.remove(os.path.join("/dev/shm", f))
    print(f"traces and logs in {work}")
    if not ok:
        print("the scan did not complete: the check covers start-up and shutdown only", file=sys.stderr)
    return 1 if bad else 0


def children(pid: int) -> list:
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as f:
            return [int(x) for x in f.read().split()]
    except OSError:
        return []


if __name__ == "__main__":
    raise SystemExit(main())
