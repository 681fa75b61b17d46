"""`pdrl sweep --backend ray --address HOST:PORT` on a real two-node Ray cluster, against the
process pool on the same grid: the tables must be the same bytes.

The script starts the cluster itself on this machine with ``ray start`` (a head and a second
node, ``--num-cpus`` each, on a loopback address only (NODE_IP), in a Ray temp folder of its own), runs the same
tiny sweep (real libsumo env, real SB3 training, real evaluation) with ``pdrl sweep --backend
process`` and with ``pdrl sweep --backend ray --address``, compares every table byte for byte
(the per-episode and per-run files with the run folders' time stamps blanked: two sweeps
started at different seconds name their runs differently), says on which nodes the Ray
tasks ran, and stops the cluster: only the processes it started (``ray start --block`` in a
session of its own, then whatever still runs with its temp folder), never ``ray stop``, which
would stop every other Ray on the machine.

    python benchmarks/ray_cluster.py [--keep DIR] [--cpus-per-node 1] [--kill-worker]

``--kill-worker`` also ``kill -9``s a Ray worker process in the middle of the Ray sweep's
evaluation: Ray runs its task again (``max_retries``) and the tables must still be the same.
Exit status 0 when everything matched. Run from the repository root: the Ray workers import
the project from the caller's folder (``PYTHONPATH`` through Ray's runtime env).
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TABLES = ("table2.csv", "table2.md", "methods.csv", "methods.md", "runs.csv", "episodes.csv",
          "episode_list.csv")
NODE_IP = "127.0.0.2"
"""A loopback address (Linux routes all of 127.0.0.0/8 to lo) that Ray keeps as it is: Ray turns
"127.0.0.1" and "localhost" into the machine's outward address (``resolve_ip_for_localhost``),
which would put the cluster on the network interface."""
STAMP = re.compile(rb"__\d{8}-\d{6}")
"""The time stamp in a run folder's name (``pdrl.experiments.train.run_name``)."""


def free_ports(n: int) -> list[int]:
    socks = []
    for _ in range(n):
        s = socket.socket()
        s.bind((NODE_IP, 0))
        socks.append(s)
    ports = [s.getsockname()[1] for s in socks]
    for s in socks:
        s.close()
    return ports


def ray_exe() -> str:
    exe = Path(sys.executable).with_name("ray")
    return str(exe) if exe.exists() else "ray"


class Cluster:
    """A started cluster: its address, and which processes are its own."""

    def __init__(self, address: str, temp: Path, procs: list[subprocess.Popen]) -> None:
        self.address, self.temp, self.procs = address, temp, procs

    def pids(self) -> set[int]:
        return _ours(self.temp, {p.pid for p in self.procs})


@contextlib.contextmanager
def local_cluster(nodes: int = 2, cpus: int = 1, log_dir: Path | None = None) -> Iterator[Cluster]:
    """A Ray cluster of ``nodes`` nodes on NODE_IP, each with ``cpus`` CPUs. Every process it
    started is stopped on the way out, whatever happened."""
    temp = Path(tempfile.mkdtemp(prefix="pdrl-ray-", dir="/tmp"))  # short: Ray's socket paths
    log_dir = log_dir or temp
    gcs, client, *agent = free_ports(2 + nodes)
    address = f"{NODE_IP}:{gcs}"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH")) if p),
           "RAY_USAGE_STATS_ENABLED": "0"}
    common = ["--block", f"--node-ip-address={NODE_IP}", f"--num-cpus={cpus}", "--num-gpus=0",
              "--disable-usage-stats"]
    procs: list[subprocess.Popen] = []

    def start(args: list[str], name: str) -> None:
        out = open(log_dir / f"{name}.log", "wb")  # noqa: SIM115 (closed with the process)
        procs.append(subprocess.Popen([ray_exe(), "start", *common, *args], stdout=out, stderr=subprocess.STDOUT,
                                      env=env, cwd=ROOT, start_new_session=True))

    try:
        start(["--head", f"--port={gcs}", f"--ray-client-server-port={client}", "--include-dashboard=false",
               f"--dashboard-agent-listen-port={agent[0]}", f"--temp-dir={temp}"], "head")
        _wait_port(gcs, procs[0])
        for k in range(1, nodes):
            start([f"--address={address}", f"--dashboard-agent-listen-port={agent[k]}"], f"node{k}")
        _wait_nodes(address, nodes, env)
        yield Cluster(address, temp, procs)
    finally:
        _stop(procs, temp)


def _wait_port(port: int, proc: subprocess.Popen, timeout: float = 90.0) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if proc.poll() is not None:
            raise RuntimeError(f"ray start --head exited with {proc.returncode}")
        with socket.socket() as s:
            if s.connect_ex((NODE_IP, port)) == 0:
                return
        time.sleep(0.5)
    raise RuntimeError(f"the Ray head did not listen on port {port} within {timeout:.0f} s")


def _wait_nodes(address: str, nodes: int, env: dict[str, str], timeout: float = 120.0) -> None:
    """Until the cluster has ``nodes`` alive nodes (asked from a short-lived driver)."""
    probe = ("import ray, sys; ray.init(address=sys.argv[1], log_to_driver=False, configure_logging=False); "
             "print(sum(n['Alive'] for n in ray.nodes()))")
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        r = subprocess.run([sys.executable, "-c", probe, address], capture_output=True, text=True, env=env,
                           cwd=ROOT, timeout=120)
        alive = r.stdout.strip().splitlines()[-1] if r.stdout.strip() else ""
        if alive.isdigit() and int(alive) >= nodes:
            return
        time.sleep(1.0)
    raise RuntimeError(f"the Ray cluster at {address} did not get {nodes} nodes within {timeout:.0f} s")


def _stop(procs: list[subprocess.Popen], temp: Path) -> None:
    """SIGTERM to each ``ray start --block`` session (it stops its node), then SIGKILL to any
    process of ours still running: those in the sessions, and those naming our temp folder."""
    for p in reversed(procs):
        with contextlib.suppress(ProcessLookupError):
            os.killpg(p.pid, signal.SIGTERM)
    for p in reversed(procs):
        try:
            p.wait(timeout=30)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGKILL)
            p.wait(timeout=10)
    sessions = {p.pid for p in procs}
    for pid in _ours(temp, sessions):
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)
    end = time.monotonic() + 15
    while (left := _ours(temp, sessions)) and time.monotonic() < end:
        time.sleep(0.5)  # killed processes take a moment to go
    if left:
        print(f"warning: Ray processes still running: {sorted(left)}", file=sys.stderr)
    else:
        shutil.rmtree(temp, ignore_errors=True)  # the session's logs (the nodes' own are in log_dir)


def _ours(temp: Path, sessions: set[int]) -> set[int]:
    """Processes in the sessions we started, or whose command line names our temp folder."""
    found = set()
    key = str(temp).encode()
    for d in Path("/proc").iterdir():
        if not d.name.isdigit() or int(d.name) == os.getpid():
            continue
        try:
            if os.getsid(int(d.name)) in sessions or key in (d / "cmdline").read_bytes():
                found.add(int(d.name))
        except (OSError, ProcessLookupError):
            continue
    return found


def write_scenarios(root: Path) -> Path:
    """The evaluation tests' crafted scenario set (test split [3, 4]) and its config."""
    from pdrl.sim import scenes

    return scenes.write_scenario_set(root, "cluster")


def sweep_args(scenario: Path, work: Path, name: str) -> list[str]:
    return ["--variants", "dqn", "--states", "base,ground_truth", "--seeds", "1,2", "--timesteps", "200",
            "--set", "checkpoint_every=0", "--set", "eval_every=0", "--set", "learning_starts=100",
            "--scenario", str(scenario), "--eval-episodes", "12", "--rule-based", "idm,mobil",
            "--runs-dir", str(work / name / "runs"), "--out", str(work / name / "out"), "--no-progress"]


class NodeLog(logging.Handler):
    """Collects the executors' 'ray: tasks per node' lines."""

    def __init__(self) -> None:
        super().__init__(logging.INFO)
        self.lines: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        if record.getMessage().startswith("ray:"):
            self.lines.append(record.getMessage())


def kill_a_ray_worker(cluster: Cluster, out: Path, stop: threading.Event, killed: list[int]) -> None:
    """Once the Ray sweep has kept an evaluated episode, kill -9 one of the cluster's Ray workers
    that is running a task (never a process of another Ray on this machine)."""
    from pdrl.experiments import partial

    while not stop.is_set() and not killed:
        time.sleep(0.1)
        if not any(partial.partial_dir(out).glob("*/*.json")):
            continue
        for pid in sorted(cluster.pids()):
            try:
                cmd = Path(f"/proc/{pid}/cmdline").read_bytes()
            except OSError:
                continue
            if cmd.startswith(b"ray::_ray_call"):
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)
                return


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--keep", default=None, help="work folder to keep (default: a temporary one)")
    ap.add_argument("--cpus-per-node", type=int, default=1)
    ap.add_argument("--kill-worker", action="store_true", help="kill -9 a Ray worker during the evaluation")
    args = ap.parse_args(argv)
    os.chdir(ROOT)
    sys.path.insert(0, str(ROOT))
    from pdrl.experiments import sweep

    work = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="pdrl-cluster-"))
    work.mkdir(parents=True, exist_ok=True)
    scenario = write_scenarios(work / "scenarios")
    handler = NodeLog()
    logging.getLogger("pdrl.experiments.executors").addHandler(handler)
    logging.getLogger("pdrl.experiments.executors").setLevel(logging.INFO)

    t0 = time.monotonic()
    assert sweep.main([*sweep_args(scenario, work, "process"), "--backend", "process", "--workers", "2"]) == 0
    t_process = time.monotonic() - t0

    killed: list[int] = []
    with local_cluster(nodes=2, cpus=args.cpus_per_node, log_dir=work) as cluster:
        address = cluster.address
        t1 = time.monotonic()
        print(f"cluster up at {address}: 2 nodes x {args.cpus_per_node} CPU ({t1 - t0 - t_process:.0f} s to start)")
        stop = threading.Event()
        killer = threading.Thread(target=kill_a_ray_worker, args=(cluster, work / "ray" / "out", stop, killed), daemon=True)
        if args.kill_worker:
            killer.start()
        try:
            rc = sweep.main([*sweep_args(scenario, work, "ray"), "--backend", "ray", "--address", address])
        finally:
            stop.set()
        t_ray = time.monotonic() - t1
        import ray

        ray.shutdown()
    assert rc == 0, f"pdrl sweep --backend ray exited with {rc}"

    same = True
    for name in TABLES:
        a = STAMP.sub(b"__STAMP", (work / "process" / "out" / name).read_bytes())
        b = STAMP.sub(b"__STAMP", (work / "ray" / "out" / name).read_bytes())
        ok = a == b
        same &= ok
        print(f"  {name:<17} {'identical' if ok else 'DIFFERENT'} ({len(a)} bytes)")
    for line in handler.lines:
        print(f"  {line}")
    nodes_used = {n for line in handler.lines for n in re.findall(r"node ([0-9a-f]{8})", line)}
    if args.kill_worker:
        print(f"  killed Ray worker pid {killed or 'none (the evaluation ended first)'}")
    print(f"process pool (2 workers): {t_process:.0f} s; Ray cluster (2 nodes): {t_ray:.0f} s; "
          f"Ray tasks ran on {len(nodes_used)} node(s); work folder {work}")
    ok = same and len(nodes_used) >= 2 and (bool(killed) or not args.kill_worker)
    print("OK" if ok else "FAILED")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
