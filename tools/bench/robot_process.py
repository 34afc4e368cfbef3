"""What one robot process of a lockstep swarm costs: resident memory, CPU and context switches per observation.

    python -m fallin.tools.bench.robot_process [--robots 4] [--ticks 300] [--json]

It runs `fallin run --clock lockstep` (random scenario, lifelike), reads the /proc/PID/status and /proc/PID/stat
of every robot, the world and the router while the run goes, and prints per process kind: resident memory
(VmRSS, and its anonymous part, not shared with other processes), threads, CPU time and context switches per
tick (voluntary: the process waited for something; involuntary: the scheduler took its CPU away). The baseline,
measured in the same run: a bare process that imports numpy and zenoh and opens a zenoh session on the run's
router. These counts hardly change with the machine's load, unlike latencies; `queued us/tick` (the threads'
run-queue delay from /proc/PID/task/*/schedstat) is the time a process was ready to run and waited for a CPU.

Exit status: 0 measured, 1 the run failed, 2 bad arguments.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass

from fallin.tools import bench
from fallin.tools.cli.terminal import table
from fallin.world import scenario as scenarios

SAMPLE_EVERY = 0.1
RUN_TIMEOUT = 600.0
_PIDS = re.compile(r"on (tcp/[0-9.:]+): router pid (\d+), world pid (\d+), robot pids (.*)$")
_CLK_TCK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
_BARE = (
    "import sys, numpy, zenoh\n"
    "c = zenoh.Config(); c.insert_json5('mode', '\"client\"'); c.insert_json5('scouting/multicast/enabled', 'false')\n"
    "c.insert_json5('connect/endpoints', '[\"%s\"]' % sys.argv[1])\n"
    "with zenoh.open(c):\n"
    "    print(open('/proc/self/status').read(), flush=True)\n"
)


@dataclass
class ProcSample:
    """One reading of a process's /proc files."""

    rss_kb: int
    anon_kb: int
    threads: int
    cpu_s: float
    voluntary: int
    involuntary: int
    queued_s: float = 0.0  # time its threads were runnable but waited for a CPU (/proc/PID/task/*/schedstat)


def parse_status(text: str) -> dict[str, int]:
    """The integer fields of /proc/PID/status that matter here (kB for the memory ones)."""
    fields = {}
    for line in text.splitlines():
        name, _, value = line.partition(":")
        if name in ("VmRSS", "RssAnon", "Threads", "voluntary_ctxt_switches", "nonvoluntary_ctxt_switches"):
            fields[name] = int(value.split()[0])
    return fields


def read_proc(pid: int) -> ProcSample | None:
    """The process's memory, threads, CPU time and context switches (of all its threads) now; None once gone."""
    voluntary = involuntary = queued_ns = 0
    try:
        with open(f"/proc/{pid}/status", encoding="ascii") as stream:
            status = parse_status(stream.read())
        with open(f"/proc/{pid}/stat", encoding="ascii") as stream:
            stat = stream.read().rsplit(")", 1)[1].split()
        for task in os.listdir(f"/proc/{pid}/task"):
            with open(f"/proc/{pid}/task/{task}/status", encoding="ascii") as stream:
                counts = parse_status(stream.read())
            voluntary += counts.get("voluntary_ctxt_switches", 0)
            involuntary += counts.get("nonvoluntary_ctxt_switches", 0)
            with open(f"/proc/{pid}/task/{task}/schedstat", encoding="ascii") as stream:
                queued_ns += int(stream.read().split()[1])  # run_delay: ns runnable, waiting for a CPU
    except (OSError, IndexError):
        return None
    cpu = (int(stat[11]) + int(stat[12])) / _CLK_TCK  # utime + stime (fields 14, 15), all threads
    return ProcSample(
        rss_kb=status.get("VmRSS", 0),
        anon_kb=status.get("RssAnon", 0),
        threads=status.get("Threads", 0),
        cpu_s=cpu,
        voluntary=voluntary,
        involuntary=involuntary,
        queued_s=queued_ns / 1e9,
    )


class Watcher:
    """Samples a set of pids until stopped; keeps each one's first reading after `mark()`, its last one with as
    many threads (a process that winds down has fewer: its counts no longer belong to the loop), and its reading
    of most resident memory."""

    def __init__(self) -> None:
        self.pids: dict[int, str] = {}
        self.first: dict[int, ProcSample] = {}
        self.last: dict[int, ProcSample] = {}
        self.peak: dict[int, ProcSample] = {}
        self._marked = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="bench-watcher", daemon=True)

    def watch(self, pids: dict[int, str]) -> None:
        self.pids = dict(pids)
        self._thread.start()

    def mark(self) -> None:
        """The loop has started: counts from here on."""
        self._marked.set()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join()

    def _loop(self) -> None:
        while not self._stop.wait(SAMPLE_EVERY):
            for pid in self.pids:
                sample = read_proc(pid)
                if sample is None:
                    continue
                if self._marked.is_set():
                    first = self.first.setdefault(pid, sample)
                    if sample.threads >= first.threads:
                        self.last[pid] = sample
                peak = self.peak.get(pid)
                if peak is None or sample.rss_kb > peak.rss_kb:
                    self.peak[pid] = sample


def bare_session(endpoint: str) -> ProcSample:
    """The floor: a process with numpy and a zenoh session open on `endpoint`, and nothing else."""
    out = subprocess.run([sys.executable, "-c", _BARE, endpoint], capture_output=True, text=True, timeout=60)
    status = parse_status(out.stdout)
    return ProcSample(status.get("VmRSS", 0), status.get("RssAnon", 0), status.get("Threads", 0), 0.0, 0, 0)


def _median(values: Sequence[float]) -> float:
    ordered = sorted(values)
    return ordered[len(ordered) // 2] if ordered else 0.0


def measure(robots: int, ticks: int, seed: int) -> dict | None:
    """Run the swarm and return its per-kind rows, or None if it failed."""
    argv = [sys.executable, "-m", "fallin.tools.cli", "run", "--scenario", "random", "--profile", "lifelike"]
    argv += ["--robots", str(robots)]
    tick = scenarios.load("random", profile="lifelike", robots=robots, seed=seed).profile.world.tick
    argv += ["--seed", str(seed), "--max-time", repr(ticks * tick), "--clock", "lockstep", "--json"]
    argv += ["--start-timeout", "300"]
    proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    watcher, bare, kinds = Watcher(), None, {}
    assert proc.stderr is not None and proc.stdout is not None
    out: list[str] = []
    reader = threading.Thread(target=lambda: out.extend(proc.stdout), daemon=True)
    reader.start()
    for line in proc.stderr:
        if (found := _PIDS.search(line)) and not watcher.pids:
            endpoint, router, world = found.group(1), int(found.group(2)), int(found.group(3))
            kinds = {int(pid): "robot" for pid in re.findall(r"\d+:(\d+)", found.group(4))}
            kinds.update({world: "world", router: "router"})
            watcher.watch(kinds)
            bare = bare_session(endpoint)
        elif " started: robots " in line:
            watcher.mark()
    proc.wait(timeout=RUN_TIMEOUT)
    reader.join()
    watcher.stop()
    summary = next((json.loads(line) for line in reversed(out) if line.startswith("{")), None)
    if summary is None or bare is None:
        return None
    done = max(summary["ticks"], 1)
    rows = []
    for kind in ("robot", "world", "router"):
        pids = [pid for pid, k in kinds.items() if k == kind and pid in watcher.last]
        first, last = watcher.first, watcher.last
        rows.append(
            {
                "process": kind,
                "count": len(pids),
                "rss_mb": _median([watcher.peak[pid].rss_kb / 1024 for pid in pids]),
                "anon_mb": _median([last[pid].anon_kb / 1024 for pid in pids]),
                "threads": _median([last[pid].threads for pid in pids]),
                "cpu_us_per_tick": _median([(last[pid].cpu_s - first[pid].cpu_s) / done * 1e6 for pid in pids]),
                "voluntary_per_tick": _median([(last[pid].voluntary - first[pid].voluntary) / done for pid in pids]),
                "involuntary_per_tick": _median(
                    [(last[pid].involuntary - first[pid].involuntary) / done for pid in pids]
                ),
                "queued_us_per_tick": _median(
                    [(last[pid].queued_s - first[pid].queued_s) / done * 1e6 for pid in pids]
                ),
            }
        )
    obs_to_cmd = (summary.get("timing") or {}).get("obs_to_cmd") or {}
    return {
        "robots": robots,
        "ticks": summary["ticks"],
        "ticks_per_second": (summary.get("timing") or {}).get("ticks_per_second"),
        "obs_to_cmd_median_us": obs_to_cmd.get("median_us"),
        "bare": asdict(bare),
        "rows": rows,
    }


def format_table(result: dict) -> str:
    bare = result["bare"]
    headers = ("process", "count", "RSS MB", "vs bare", "anon MB", "threads", "CPU us/tick", "queued us/tick")
    headers += ("vol cs/tick", "invol")
    body = [("bare numpy+zenoh", "1", f"{bare['rss_kb'] / 1024:.1f}", "1.00x", f"{bare['anon_kb'] / 1024:.1f}")]
    body[0] += (str(bare["threads"]), "-", "-", "-", "-")
    for row in result["rows"]:
        body.append(
            (
                row["process"],
                str(row["count"]),
                f"{row['rss_mb']:.1f}",
                f"{row['rss_mb'] / (bare['rss_kb'] / 1024):.2f}x" if bare["rss_kb"] else "-",
                f"{row['anon_mb']:.1f}",
                f"{row['threads']:.0f}",
                f"{row['cpu_us_per_tick']:.0f}",
                f"{row['queued_us_per_tick']:.0f}",
                f"{row['voluntary_per_tick']:.2f}",
                f"{row['involuntary_per_tick']:.2f}",
            )
        )
    return table(headers, body)


def main(argv: list[str] | None = None) -> int:
    parser = bench.parser("robot_process", __doc__)
    parser.add_argument("--robots", type=int, default=4, help="robot processes (default 4)")
    parser.add_argument("--ticks", type=int, default=300, help="ticks of the run (default 300)")
    parser.add_argument("--seed", type=int, default=2, help="seed of the random scenario (default 2)")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    args = parser.parse_args(argv)
    if args.robots < 1 or args.ticks < 1:
        print("bench: --robots and --ticks must be >= 1", file=sys.stderr)
        return 2
    started = time.monotonic()
    result = measure(args.robots, args.ticks, args.seed)
    if result is None:
        print("bench: the run failed", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(result))
        return 0
    print(
        f"{args.robots} robot processes, lockstep, lifelike random scenario, {result['ticks']} ticks "
        f"({time.monotonic() - started:.0f} s); per process kind, the median over its processes"
    )
    print(format_table(result))
    print("RSS: peak VmRSS (shared library pages included); anon: RssAnon, the process's own memory")
    print("per tick: CPU time (utime + stime), time runnable but queued for a CPU (schedstat's run_delay) and")
    print("context switches, from the loop's start to its end, / ticks")
    print(f"ticks/s {result['ticks_per_second']}, obs -> cmd median {result['obs_to_cmd_median_us']} µs")
    return 0


if __name__ == "__main__":
    sys.exit(main())
