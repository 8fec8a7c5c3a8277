"""Progress while a command blocks: the heartbeat (jaxsat.cli.heartbeat) shows the activity
under way (jaxsat.activity) on a terminal within 2 s and refreshes it, here against fake slow
compiles (a stream that says it is a terminal and records when each write came)."""

from __future__ import annotations

import threading
import time

import pytest

from jaxsat import activity
from jaxsat.cli.heartbeat import Heartbeat


class Stream:
    """A text stream that records (time.monotonic(), text) of every write."""

    def __init__(self, tty: bool):
        self.tty, self.writes, self._lock = tty, [], threading.Lock()

    def isatty(self):
        return self.tty

    def write(self, text):
        with self._lock:
            self.writes.append((time.monotonic(), text))
        return len(text)

    def flush(self):
        pass

    def about(self, needle: str) -> list[tuple[float, str]]:
        with self._lock:
            return [(t, s) for t, s in self.writes if needle in s]


def _gaps(times: list[float]) -> list[float]:
    return [b - a for a, b in zip(times, times[1:])]


def test_terminal_line_within_2s_refreshed_and_erased():
    s = Stream(tty=True)
    with Heartbeat(s):
        t0 = time.monotonic()
        with activity.doing("compiling 3 programs"):
            time.sleep(5.0)  # a fake slow compile
        t1 = time.monotonic()
        time.sleep(1.5)  # nothing under way: nothing written
    lines = s.about("compiling 3 programs ... ")
    times = [t for t, _ in lines]
    assert times and times[0] - t0 <= 2.0
    assert len(lines) >= 3 and max(_gaps(times + [t1])) <= 2.5
    assert all(x.startswith("\r") and x.endswith("\x1b[K") for _, x in lines)
    assert lines[-1][1].split(" ... ")[1].startswith(("0m04s", "0m05s"))  # elapsed, refreshed
    assert [x for _, x in s.writes[len(lines) :]] == ["\r\x1b[K"]  # erased at the end
    assert s.writes[-1][0] <= t1  # then silence


def test_eta_once_known_and_nothing_into_a_pipe():
    s, pipe = Stream(tty=True), Stream(tty=False)
    with Heartbeat(s), Heartbeat(pipe):
        with activity.doing("training to step 10", left_s=100.0):
            time.sleep(1.2)
    lines = s.about("training to step 10 ... ")
    assert lines and ", ETA 1m" in lines[0][1]  # the job's time left, from 100 s down
    assert pipe.writes == []  # a log or a captured stderr gets only the command's own lines


def test_quick_activity_shows_nothing_and_nested_one_shows_the_inner():
    s = Stream(tty=True)
    with Heartbeat(s):
        with activity.doing("outer"):
            with activity.doing("inner: a first call"):
                time.sleep(1.0)
        with activity.doing("quick"):
            time.sleep(0.05)
    assert s.about("inner: a first call ... ") and not s.about("outer ...")
    assert not s.about("quick")
    assert activity.current() is None


@pytest.fixture(scope="module")
def evaluate():
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location(
        "evaluate", Path(__file__).parents[1] / "evaluate.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_sweep_says_it_compiles_within_2s(evaluate, tmp_path, monkeypatch):
    """`evaluate.py sweep` with a chunk program whose first call takes 5 s more: from the
    command's start to the end of that call no silence over 2.5 s, and the line names it."""
    import contextlib
    import io

    import jax.numpy as jnp

    import jaxsat.sweep.run as sweep_run
    from jaxsat.training import checkpoints

    real = sweep_run._chunk_program
    slow = {}

    def slow_first_call(*a, **kw):
        slow.setdefault("t0", time.monotonic())
        if len(slow) == 1:
            time.sleep(5.0)
        out = real(*a, **kw)
        slow.setdefault("t1", time.monotonic())
        return out

    def pd_policy(obs):
        return jnp.clip(-20.0 * obs[..., :3] - 0.5 * obs[..., 3:], -1.0, 1.0)

    monkeypatch.setattr(sweep_run, "_chunk_program", slow_first_call)
    monkeypatch.setattr(checkpoints, "load_policy", lambda path=None, **kw: pd_policy)
    f = tmp_path / "hb.toml"
    f.write_text('name = "hb"\nscenario = "exp1"\nreplicates = 2\n[factors]\nplant = "cw"\n')
    err = Stream(tty=True)
    t0 = time.monotonic()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = evaluate.main(["sweep", str(f), "--out", str(tmp_path / "hb.parquet")])
    assert rc == 0
    lines = err.about("first chunk (2 runs) ... ")  # "compiling, then" unless compiled here
    assert lines and lines[0][0] - slow["t0"] <= 2.0
    times = [t0] + [t for t, _ in err.writes if t <= slow["t1"]] + [slow["t1"]]
    assert max(_gaps(times)) <= 2.5


def test_training_segments_as_activities(tmp_path):
    """train_ppo's progress_fn: the first eval's compile, then the training compile, then each
    stretch to the next eval, with the run's time left once two trained evals are in."""
    import types

    from jaxsat.training.ppo import _Progress

    run = types.SimpleNamespace(
        start_step=0,
        resumed=False,
        prior_wall_s=0.0,
        metrics_path=tmp_path / "metrics.jsonl",
        config=types.SimpleNamespace(eval_interval=100),
        task="waypoint",
    )
    p = _Progress(run, 300, log=lambda s: None)
    seen = []
    with p.blocking():
        seen.append(activity.current())
        for step in (0, 100, 200, 300):
            p(step, {"training/sps": 1.0, "eval/episode_success": 0.5})
            seen.append(activity.current())
    assert activity.current() is None
    what = [a.what if a else None for a in seen]
    assert what == [
        "compiling the evaluation program, then the first eval",
        "compiling the training program, then training to the next eval (step 100 of 300)",
        "training to the next eval (step 200 of 300)",
        "training to the next eval (step 300 of 300)",
        None,
    ]
    assert [a.left_s is None for a in seen[:3]] == [True, True, True]
    assert seen[3].left_s is not None and seen[3].left_s >= 0  # the rate known from eval 2


def test_hl_iterations_eta_from_the_iterations_after_the_first():
    from jaxsat.training.hl_ppo import _iteration_activity

    h = [{"rollout_s": 30.0, "update_s": 10.0}, {"rollout_s": 2.0, "update_s": 1.0}]
    assert _iteration_activity(0, 0, 10, []) == (
        "iteration 1/10: compiling the rollout and update programs",
        None,
    )
    assert _iteration_activity(1, 0, 10, h[:1]) == ("iteration 2/10", None)  # only the compile
    assert _iteration_activity(2, 0, 10, h) == ("iteration 3/10", 8 * 3.0)
