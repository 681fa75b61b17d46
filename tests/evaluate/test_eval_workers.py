"""Dead workers: a real ``kill -9`` of a real worker process, in the pool and in a real evaluation.

The evaluation must go on (the chunk runs again on a new worker) and give the bytes of an
undisturbed evaluation; a chunk whose worker keeps dying stops with an error naming the run and
the episode, and the rerun plays only the episodes that were not finished."""

from __future__ import annotations

import logging
import os
import signal
import threading
import time
from pathlib import Path

import pandas as pd
import pytest

from pdrl.experiments import evaluate, partial
from pdrl.experiments.evaluate import evaluate_runs
from pdrl.experiments.executors import WorkerLost, WorkerPool
from tests.evaluate.conftest import eval_config
from tests.evaluate.test_eval_sweep import _same_numbers, _sweep


def _die_once(task):
    """Kill this worker the first time task ``x`` runs (a flag file remembers it)."""
    flag_dir, x, victim = task
    flag = Path(flag_dir, f"{x}.died")
    if x == victim and not flag.exists():
        flag.write_text(str(os.getpid()))
        os.kill(os.getpid(), signal.SIGKILL)
    time.sleep(0.2)
    return x * x


def _die_always(task):
    _, x, victim = task
    if x == victim:
        os.kill(os.getpid(), signal.SIGKILL)
    time.sleep(0.2)
    return x


def test_pool_runs_a_killed_task_again(tmp_path, caplog):
    tasks = [(str(tmp_path), x, 2) for x in range(6)]
    with caplog.at_level(logging.WARNING), WorkerPool("process", workers=2, progress=False) as pool:
        assert pool.map(_die_once, tasks) == [x * x for x in range(6)]
        assert pool.map(_die_once, tasks) == [x * x for x in range(6)]  # the rebuilt pool is kept
    assert (tmp_path / "2.died").exists()
    assert "a worker died running task 2 (worker pid" in caplog.text and "SIGKILL" in caplog.text


def test_pool_gives_up_on_a_task_that_keeps_killing_its_worker(tmp_path):
    with WorkerPool("process", workers=2, progress=False, max_retries=1) as pool:
        with pytest.raises(WorkerLost, match=r"task 3: its worker process died 2 time\(s\).*SIGKILL") as err:
            pool.map(_die_always, [(str(tmp_path), x, 3) for x in range(6)])
        assert err.value.index == 3  # not the tasks whose workers the broken pool stopped
        assert pool.map(abs, [-1, -2]) == [1, 2]  # and the pool works again


class Killer(threading.Thread):
    """``kill -9`` the worker playing a task of ``pool`` once at least one episode is kept in
    ``out`` (any task when ``out`` is None): the first task seen starting after that (``fresh``) or
    the first seen running, ``delay`` seconds into it; then, ``times - 1`` more times, that same
    task again on each new worker, at once. A freshly started task still has all its episodes to
    play, so its rerun is sure to be running long enough to be killed again."""

    def __init__(self, pool: WorkerPool, out: Path | None, times: int, delay: float = 0.1,
                 fresh: bool = False) -> None:
        super().__init__(daemon=True)
        self.pool, self.out, self.times, self.delay, self.fresh = pool, out, times, delay, fresh
        self.killed: list[int] = []
        self.target: str | None = None
        self.seen: set[str] | None = None
        self.stop = threading.Event()

    def run(self) -> None:
        while not self.stop.is_set() and len(self.killed) < self.times:
            # waiting for a fresh task (a chunk of a few short episodes) or a rerun: poll often enough to
            # see it before it ends
            time.sleep(0.05 if self.target is None and self.seen is None else 0.002)
            running = self.pool.running_dir
            if running is None or (self.out is not None
                                   and not any(partial.partial_dir(self.out).glob("*/*.json"))):
                continue
            markers = sorted(running.glob("[0-9]*"))
            if self.fresh and self.seen is None:
                self.seen = {m.name for m in markers}  # running already: not fresh
                continue
            for marker in markers:
                if self.target not in (None, marker.name) or (
                        self.target is None and self.fresh and marker.name in (self.seen or ())):
                    continue
                try:
                    pid = int(marker.read_text())
                except (OSError, ValueError):
                    continue
                if pid in self.killed:
                    continue
                if self.target is None:
                    time.sleep(self.delay)  # into its task; a rerun is killed at once
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    continue
                self.target = marker.name
                self.killed.append(pid)
                break


def test_evaluation_survives_a_killed_worker(tmp_path, trained_runs, scenario, evaluated, process_pool, caplog):
    """The same evaluation as the ``evaluated`` fixture's, with one of its two workers killed
    during an episode: the same bytes in the per-episode file."""
    out = tmp_path / "out"
    killer = Killer(process_pool, out, times=1)
    killer.start()
    try:
        with caplog.at_level(logging.WARNING):
            evaluate_runs(trained_runs, out, eval_config(scenario), pool=process_pool)
    finally:
        killer.stop.set()
        killer.join()
    assert len(killer.killed) == 1, "the worker was not killed during the evaluation"
    assert "a worker died running task" in caplog.text and "SIGKILL" in caplog.text
    ref = evaluated[0]
    for name in ("episodes.csv", "episode_list.csv"):
        assert (out / name).read_bytes() == (ref / name).read_bytes(), name
    assert not partial.partial_dir(out).exists()  # the kept episodes are in episodes.csv now


def test_worker_dying_again_and_again_stops_then_the_rerun_plays_only_the_rest(
        tmp_path, trained_runs, scenario, evaluated, caplog):
    """A chunk whose worker dies every time: after the retries, an error naming the run and the
    episode; the finished episodes stay, and a rerun plays only the missing ones and gives the
    undisturbed numbers."""
    out = tmp_path / "out"
    runs = trained_runs[:2]
    cfg = eval_config(scenario, rule_based=("idm",), retries=1)
    with WorkerPool("process", workers=2, progress=False, max_retries=1) as pool:
        killer = Killer(pool, out, times=2, delay=0.02, fresh=True)
        killer.start()
        try:
            with pytest.raises(RuntimeError) as err:
                evaluate_runs(runs, out, cfg, pool=pool)
        finally:
            killer.stop.set()
            killer.join()
    msg = str(err.value)
    assert len(killer.killed) == 2
    assert "a worker died 2 times while playing " in msg and ", episode " in msg and "scenario 03-" in msg
    assert "(run " in msg or "(replay traffic)" in msg
    assert "run the same evaluation again" in msg
    kept = list(partial.partial_dir(out).glob("*/*.json"))
    total = 3 * len(set(evaluated[1]["episode"]))
    assert 0 < len(kept) < total
    assert not (out / "episodes.csv").exists()

    with caplog.at_level(logging.WARNING):
        df = evaluate_runs(runs, out, cfg, workers=2)  # a fresh pool of its own
    assert f"kept {len(kept)} finished episodes" in caplog.text
    assert f"playing the {total - len(kept)} missing" in caplog.text
    ref = evaluated[1]
    ref = ref[ref["run"].isin([Path(r).name for r in runs]) | (ref["method"] == "idm")].reset_index(drop=True)
    pd.testing.assert_frame_equal(df, ref)
    assert not partial.partial_dir(out).exists()


def test_sweep_survives_a_worker_killed_while_training(tmp_path, scenario, evaluated, caplog):
    """kill -9 of a worker in the middle of training a cell: the cell trains again on a new worker
    and the sweep gives the numbers of the runs trained in the test process."""
    with WorkerPool("process", workers=2, progress=False) as pool:
        killer = Killer(pool, None, times=1, delay=0.5)
        killer.start()
        try:
            with caplog.at_level(logging.WARNING):
                run_dirs, df, _ = _sweep(tmp_path, scenario, "process", 2, pool=pool)
        finally:
            killer.stop.set()
            killer.join()
    assert len(killer.killed) == 1
    assert "a worker died running task " in caplog.text  # a cell, while training (not between tasks)
    assert len(run_dirs) == 2 and all(Path(d, "final_model.zip").exists() for d in run_dirs)
    _same_numbers(df, evaluated[1])


def test_an_evaluation_of_part_of_the_runs_hands_its_episodes_to_the_whole(
        tmp_path, trained_runs, scenario, evaluated, process_pool, caplog):
    """``keep``: an evaluation of one run keeps its finished episodes in the folder the evaluation
    of all the runs reads (and leaves it there); that one plays only the other run's episodes and
    gives the numbers of an undisturbed evaluation, then clears the folder."""
    whole = tmp_path / "whole"
    shared = partial.partial_dir(whole)
    cfg = eval_config(scenario, rule_based=("idm",))
    first = evaluate_runs(trained_runs[:1], tmp_path / "part", cfg, pool=process_pool, keep=str(shared))
    kept = list(shared.glob("*/*.json"))
    assert len(kept) == len(first) > 0  # the run's episodes and idm's, left in place
    with caplog.at_level(logging.WARNING):
        df = evaluate_runs(trained_runs[:2], whole, cfg, pool=process_pool)
    assert f"kept {len(kept)} finished episodes" in caplog.text
    ref = evaluated[1]
    ref = ref[ref["run"].isin([Path(r).name for r in trained_runs[:2]]) | (ref["method"] == "idm")]
    pd.testing.assert_frame_equal(df, ref.reset_index(drop=True))
    assert not shared.exists()


def test_cli_keep_hands_the_episodes_to_a_later_evaluation(tmp_path, scenario, caplog):
    """``pdrl evaluate --keep DIR``: the folder is left in place, and an evaluation of more methods
    with the same DIR plays only what is not in it, with the same numbers for what is."""
    shared = tmp_path / "kept"
    common = ["--episodes", "3", "--scenario", str(scenario), "--recordings", "3", "--workers", "1",
              "--no-progress", "--no-figures", "--keep", str(shared)]
    assert evaluate.main(["--rule-based", "idm", "--out", str(tmp_path / "part"), *common]) == 0
    assert len(list(shared.glob("*/*.json"))) == 3
    with caplog.at_level(logging.WARNING):
        assert evaluate.main(["--rule-based", "idm,mobil", "--out", str(tmp_path / "whole"), *common]) == 0
    assert "kept 3 finished episodes" in caplog.text and "playing the 3 missing" in caplog.text
    assert len(list(shared.glob("*/*.json"))) == 6  # still there, with mobil's episodes too
    part = pd.read_csv(tmp_path / "part" / "episodes.csv")
    whole = pd.read_csv(tmp_path / "whole" / "episodes.csv")
    pd.testing.assert_frame_equal(whole[whole["method"] == "idm"].reset_index(drop=True), part)
