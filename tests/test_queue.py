"""The run queue (catwalk_jax/queue.py, training/queue_file.py, training/queue.py): validation,
order, skip and resume rules, time limits, signals, the dry run, and one train job stopped and
continued end to end.

The jobs are `python -c` one-liners (a second each) except the last test's smoke training."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest
import yaml

from catwalk_jax import queue as queue_cli
from catwalk_jax.training import queue as tq
from catwalk_jax.training import queue_file

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def py(code: str) -> list[str]:
    return ["python", "-c", code]


def write_queue(tmp_path, jobs, **top) -> str:
    path = tmp_path / "q.yaml"
    path.write_text(yaml.safe_dump({"out": str(tmp_path / "out"), **top, "jobs": jobs},
                                   sort_keys=False))
    return str(path)


def run_cli(path, *args, wait=True, **kw):
    argv = [sys.executable, "-m", "catwalk_jax.queue", f"file={path}", *args]
    if not wait:
        return subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True, **kw)
    return subprocess.run(argv, cwd=ROOT, capture_output=True, text=True, timeout=240, **kw)


def states(tmp_path) -> dict:
    with open(tmp_path / "out" / tq.STATE_FILE) as f:
        return json.load(f)["jobs"]


def wait_for(predicate, timeout=60.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return
        time.sleep(0.1)
    raise AssertionError("timed out waiting")


BAD_QUEUES = [
    ({"jobs": [{"name": "a", "command": ["true"], "colour": 1}]}, "job 'a': unknown key 'colour'"),
    ({"jobs": [{"name": "a", "command": ["true"]}, {"name": "a", "command": ["true"]}]},
     "job 'a': name: used twice"),
    ({"jobs": [{"name": "a", "command": ["true"], "after": ["b"]}]},
     "job 'a': after: unknown job 'b'"),
    ({"jobs": [{"name": "a", "command": ["true"], "after": ["b"]},
               {"name": "b", "command": ["true"], "after": ["a"]}]}, "after: a cycle among a, b"),
    ({"jobs": [{"name": "a", "command": ["true"], "train": {"seed": 0}}]},
     "job 'a': exactly one of train, evaluate, export, command per job; it has train and command"),
    ({"jobs": [{"name": "a", "command": ["true"], "time_limit_min": "soon"}]},
     "job 'a': time_limit_min: expected a number >= 0"),
    ({"jobs": [{"name": "a", "train": ["seed=0"]}]}, "job 'a': train: expected a mapping"),
    ({"jobs": [{"name": "a", "train": {"resume": "x"}}]}, "key 'resume' is the queue's own"),
    ({"jobs": [{"name": "a/b", "command": ["true"]}]}, "jobs[0]: name: expected letters"),
    ({"jobs": [], "deadline": 3}, "unknown key 'deadline'; allowed: out, jobs, deadline_min"),
    ({"jobs": [{"name": "a", "command": ["true"]}], "on_failure": "retry"},
     "on_failure: 'retry' is not one of stop, continue"),
]


@pytest.mark.parametrize("raw, message", BAD_QUEUES)
def test_bad_queue_is_one_line_exit_2_nothing_created(tmp_path, capsys, raw, message):
    path = tmp_path / "q.yaml"
    path.write_text(yaml.safe_dump({"out": str(tmp_path / "out"), **raw}))
    assert queue_cli.main([f"file={path}"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: ") and message in err, err
    assert sorted(os.listdir(tmp_path)) == ["q.yaml"]


def test_bad_command_line_and_unreadable_yaml(tmp_path, capsys):
    (tmp_path / "q.yaml").write_text("jobs: [a, b\n")
    assert queue_cli.main([f"file={tmp_path / 'q.yaml'}"]) == 2
    assert "not valid YAML" in capsys.readouterr().err
    assert queue_cli.main(["--dry-run"]) == 2
    assert "write dry_run=true" in capsys.readouterr().err
    assert queue_cli.main(["--help"]) == 0
    assert "usage: python -m catwalk_jax.queue file=QUEUE.yaml" in capsys.readouterr().out


def test_run_order_follows_after_then_file_order():
    jobs = [queue_file.Job("c", "command", argv=("x",), after=("b",)),
            queue_file.Job("a", "command", argv=("x",)),
            queue_file.Job("b", "command", argv=("x",), after=("a",)),
            queue_file.Job("d", "command", argv=("x",))]  # fmt: skip
    assert [j.name for j in queue_file.run_order(jobs)] == ["a", "b", "c", "d"]


def test_train_command_fresh_and_resumed():
    queue = queue_file.parse_queue({"out": "runs/q", "jobs": [
        {"name": "t", "train": {"seed": 1, "experiment": "smoke", "ppo": {"num_envs": 8},
                                "hyper.learning_rate": 3e-4, "time_limit_min": 5}}]})
    job = queue.jobs[0]
    fresh = tq.command(queue, job)[3:]
    assert fresh == ["experiment=smoke", "seed=1", "ppo.num_envs=8", "hyper.learning_rate=0.0003",
                     "out_dir=runs/q/t", "time_limit_min=5"]
    resumed = tq.command(queue, job, resume=True, time_limit_min=2.5)[3:]
    assert resumed == ["resume=runs/q/t", "seed=1", "ppo.num_envs=8", "hyper.learning_rate=0.0003",
                       "time_limit_min=2.5"]


def test_jobs_run_in_order_and_done_jobs_are_skipped(tmp_path):
    trace = tmp_path / "trace.txt"
    append = "import sys; open(sys.argv[1], 'a').write(sys.argv[2] + '\\n')"
    path = write_queue(tmp_path, [
        {"name": "second", "after": ["first"], "command": py(append) + [str(trace), "second"]},
        {"name": "first", "command": py(append) + [str(trace), "first"]},
    ])
    done = run_cli(path)
    assert done.returncode == 0, done.stdout + done.stderr
    assert trace.read_text().split() == ["first", "second"]
    assert {n: s["status"] for n, s in states(tmp_path).items()} == {"first": "done",
                                                                      "second": "done"}
    again = run_cli(path)
    assert again.returncode == 0
    assert trace.read_text().split() == ["first", "second"]  # nothing ran twice
    assert "first: skip (done)" in again.stdout and "second: skip (done)" in again.stdout
    log = (tmp_path / "out" / "logs" / "first.log").read_text()
    assert log.count("===== attempt") == 1


def test_failed_job_stops_the_queue_and_is_retried(tmp_path):
    flag = tmp_path / "fixed"
    path = write_queue(tmp_path, [
        {"name": "flaky",
         "command": py(f"import os, sys; sys.exit(0 if os.path.exists({str(flag)!r}) else 4)")},
        {"name": "later", "after": ["flaky"], "command": py("pass")},
        {"name": "other", "command": py("pass")},
    ])  # fmt: skip
    first = run_cli(path)
    assert first.returncode == 1
    assert states(tmp_path)["flaky"]["status"] == "failed"
    assert states(tmp_path)["flaky"]["exit_code"] == 4
    assert states(tmp_path)["other"]["status"] == "pending"  # stopped before it
    going_on = run_cli(path, "on_failure=continue")
    assert going_on.returncode == 1 and "later: waiting for flaky" in going_on.stdout
    assert states(tmp_path)["other"]["status"] == "done"
    flag.write_text("")
    fixed = run_cli(path)
    assert fixed.returncode == 0
    assert states(tmp_path)["flaky"]["attempts"] == 3
    assert states(tmp_path)["later"]["status"] == "done"


def test_queue_killed_mid_job_restarts_it_and_leaves_no_orphan(tmp_path):
    marker = tmp_path / "started"
    # The first attempt sleeps (the queue is killed then); a second one finishes at once.
    code = (f"import os, time; first = not os.path.exists({str(marker)!r}); "
            f"open({str(marker)!r}, 'a').close(); time.sleep(60 if first else 0)")
    path = write_queue(tmp_path, [{"name": "sleepy", "command": py(code)}])
    proc = run_cli(path, wait=False)
    wait_for(lambda: marker.exists())
    pid = states(tmp_path)["sleepy"]["pid"]
    assert states(tmp_path)["sleepy"]["status"] == "running"
    proc.kill()
    proc.communicate()
    wait_for(lambda: not os.path.exists(f"/proc/{pid}") or _zombie(pid), timeout=10)
    again = run_cli(path)
    assert again.returncode == 0, again.stdout + again.stderr
    assert "restart (attempt 2) [cut off: its queue process was killed]" in again.stdout
    state = states(tmp_path)["sleepy"]
    assert state["status"] == "done" and state["attempts"] == 2
    assert (tmp_path / "out" / "logs" / "sleepy.log").read_text().count("===== attempt") == 2


def _zombie(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(") ")[1].startswith("Z")
    except OSError:
        return True


def test_time_limit_ends_a_sleeping_job_and_sigkill_follows(tmp_path):
    stubborn = "import signal, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); time.sleep(60)"
    path = write_queue(tmp_path, [
        {"name": "sleeper", "command": py("import time; time.sleep(60)"), "time_limit_min": 0.02},
        {"name": "stubborn", "command": py(stubborn), "time_limit_min": 0.02},
    ], kill_grace_s=1, on_failure="continue")  # fmt: skip
    t0 = time.monotonic()
    result = run_cli(path)
    assert time.monotonic() - t0 < 30
    assert result.returncode == 1
    jobs = states(tmp_path)
    assert jobs["sleeper"]["status"] == "failed" and jobs["sleeper"]["exit_code"] == 143
    assert "time limit" in jobs["sleeper"]["reason"]
    assert jobs["stubborn"]["status"] == "failed" and jobs["stubborn"]["exit_code"] == 137


def test_sigterm_to_the_queue_is_passed_on_and_recorded_interrupted(tmp_path):
    got = tmp_path / "got_sigterm"
    code = (f"import signal, sys, time\n"
            f"def stop(*_):\n    open({str(got)!r}, 'w').close(); sys.exit(143)\n"
            f"signal.signal(signal.SIGTERM, stop); print('ready', flush=True); time.sleep(60)")
    path = write_queue(tmp_path, [{"name": "saver", "command": py(code)}])
    proc = run_cli(path, wait=False)
    log = tmp_path / "out" / "logs" / "saver.log"
    wait_for(lambda: log.exists() and "ready" in log.read_text())
    proc.send_signal(signal.SIGTERM)
    out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 143, out
    assert got.exists()
    assert states(tmp_path)["saver"]["status"] == "interrupted"


def test_dry_run_prints_the_plan_and_creates_nothing(tmp_path):
    path = write_queue(tmp_path, [
        {"name": "train-a", "train": {"experiment": "smoke", "iterations": 2}},
        {"name": "export-a", "after": ["train-a"],
         "export": {"run": "R", "seed": 0, "out": "R/s0.npz"}},
        {"name": "score", "after": ["export-a"],
         "evaluate": {"protocol": "elegance", "policy": ["R/s0.npz", "R/s1.npz"], "name": "a"}},
    ])
    result = run_cli(path, "dry_run=true")
    assert result.returncode == 0, result.stderr
    out_dir = tmp_path / "out"
    assert result.stdout.splitlines() == [
        f"queue {path}: 3 jobs, out {out_dir} (state: none yet)",
        f"run      train-a: python -m catwalk_jax.train experiment=smoke iterations=2 "
        f"out_dir={out_dir}/train-a",
        "run      export-a (after train-a): python -m catwalk_jax.deploy.export run=R seed=0 "
        "out=R/s0.npz",
        "run      score (after export-a): python -m catwalk_jax.evaluate protocol=elegance "
        "policy=R/s0.npz policy=R/s1.npz name=a",
    ]
    assert not out_dir.exists()


def test_train_decisions_from_the_run_folder(tmp_path):
    queue = queue_file.parse_queue({"out": str(tmp_path), "jobs": [
        {"name": "t", "train": {"experiment": "smoke", "iterations": 10}}]})
    job, folder = queue.jobs[0], tmp_path / "t"
    pending = tq.JobState()
    assert tq.decide(queue, job, pending).action == "run"
    folder.mkdir()
    (folder / "metrics.jsonl").write_text("")
    assert tq.decide(queue, job, tq.JobState(status="running")).action == "restart"
    (folder / "checkpoints" / "4").mkdir(parents=True)
    assert tq.decide(queue, job, pending).action == "resume"
    summary = {"iterations": 4, "stopped_by_time_limit": True}
    (folder / "summary.json").write_text(json.dumps(summary))
    assert tq.decide(queue, job, pending) == tq.Decision("resume", "time limit at iteration 4 "
                                                                   "of 10")  # fmt: skip
    (folder / "summary.json").write_text(json.dumps({**summary, "iterations": 10}))
    assert tq.decide(queue, job, pending).action == "done"  # the limit hit on the last chunk
    (folder / "summary.json").write_text(json.dumps({"iterations": 10}))
    raised = queue_file.parse_queue({"out": str(tmp_path), "jobs": [
        {"name": "t", "train": {"experiment": "smoke", "iterations": 20}}]})
    assert tq.decide(raised, raised.jobs[0], pending) == tq.Decision(
        "resume", "stopped at iteration 10 of 20")  # a raised `iterations` continues the run
    (folder / "summary.json").write_text(json.dumps({"iterations": 10, "in_progress": True}))
    assert tq.decide(queue, job, pending).action == "resume"
    assert tq.decide(queue, job, tq.JobState(status="done")).action == "skip"


def test_deadline_leaves_jobs_pending_and_caps_train():
    queue = queue_file.parse_queue({"out": "o", "deadline_min": 10, "deadline_margin_min": 2,
                                    "jobs": [{"name": "t", "train": {"time_limit_min": 30}},
                                             {"name": "c", "command": ["x"]}]})
    train, other = queue.jobs
    now = time.monotonic()
    assert queue_cli.limits(queue, train, now) == (True, None, pytest.approx(8.0, abs=0.02))
    may, limit_s, _ = queue_cli.limits(queue, other, now)
    assert may and limit_s == pytest.approx(600, abs=1)
    assert queue_cli.limits(queue, other, now - 8.5 * 60) == (False, None, None)


# The one real training: a smoke run stopped by its time limit after its first iteration, then
# continued with resume= by the next invocation, which reaches iterations=2 and marks it done.
def test_train_job_stopped_by_time_limit_is_resumed_and_done(tmp_path):
    path = write_queue(tmp_path, [
        {"name": "smoke", "train": {"experiment": "smoke", "iterations": 2, "tensorboard": False,
                                    "time_limit_min": 0.0001}},
        {"name": "after-train", "after": ["smoke"], "command": py("pass")},
    ])  # fmt: skip
    first = run_cli(path)
    assert first.returncode == queue_cli.EXIT_UNFINISHED, first.stdout + first.stderr
    job = states(tmp_path)["smoke"]
    assert job["status"] == "interrupted" and job["reason"] == "time limit at iteration 1 of 2"
    assert "after-train: waiting for smoke" in first.stdout
    second = run_cli(path)
    assert second.returncode == 0, second.stdout + second.stderr
    assert f"resume={tmp_path / 'out' / 'smoke'}" in second.stdout
    job = states(tmp_path)["smoke"]
    assert job["status"] == "done" and job["attempts"] == 2
    summary = json.loads((tmp_path / "out" / "smoke" / "summary.json").read_text())
    assert summary["iterations"] == 2
    metrics = (tmp_path / "out" / "smoke" / "metrics.jsonl").read_text().splitlines()
    assert [json.loads(m)["iteration"] for m in metrics] == [1, 2]
    assert states(tmp_path)["after-train"]["status"] == "done"
    log = (tmp_path / "out" / "logs" / "smoke.log").read_text()
    assert "===== attempt 2 (resume)" in log
