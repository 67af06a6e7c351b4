"""A declarative, resumable run queue: a YAML list of jobs, run by one command, continued by
running the same command again (`python -m catwalk_jax.queue`, docs/gpu.md). The file's format
and its validation: training/queue_file.py; here, what an invocation does with each job.

Every job runs as a subprocess (one job's crash cannot take the queue down) with its output
appended to OUT/logs/NAME.log. The state file is the record of what finished; a train job's
run folder (OUT/NAME unless `out_dir` is given) is the record of how far it got, so a queue
killed with SIGKILL continues from the run's last checkpoint. The rules (`decide`):

- done in the state file: skipped.
- train: a summary.json that is final (not in progress, not stopped by a signal) and has
  reached its `iterations` (the job's key, else the run's config.yaml) means done; else a
  checkpoint means `resume=`; a folder with neither is moved aside to NAME.broken-K and the
  run starts afresh. So a run stopped by its time limit before its iterations is left
  interrupted, and the next invocation continues it.
- other kinds: run again from the start (they are cheap and write their outputs at the end).

This module imports no JAX: the queue process stays small and answers --help at once.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shlex
import sys
import time
from collections.abc import Mapping, Sequence
from typing import Any

from catwalk_jax.training.queue_file import Job, Queue, QueueError

MODULES = {"train": "catwalk_jax.train", "evaluate": "catwalk_jax.evaluate",
           "export": "catwalk_jax.deploy.export"}  # fmt: skip
STATUSES = ("pending", "running", "done", "failed", "interrupted")
STATE_FILE = "queue_state.json"


@dataclasses.dataclass
class JobState:
    status: str = "pending"
    exit_code: int | None = None
    started: str | None = None
    ended: str | None = None
    attempts: int = 0
    reason: str = ""  # why it is failed or interrupted, or how it was found done
    pid: int | None = None  # of the running attempt
    command: str = ""  # the last attempt's argv, shell-quoted


# ---------------------------------------------------------------------------------------------
# Commands.


def _text(value: Any) -> str:
    """A value as the key=value grammar reads it (YAML: true, null, [1, 2])."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if value is None:
        return "null"
    if isinstance(value, float):  # repr: every digit (`:g` would round 0.1234567)
        return str(int(value)) if value.is_integer() else repr(value)
    if isinstance(value, tuple):
        return "[" + ", ".join(_text(v) for v in value) + "]"
    return str(value)


def run_dir(queue: Queue, job: Job) -> str:
    """A train job's run folder: its out_dir, else OUT/NAME."""
    return str(job.arg("out_dir") or os.path.join(queue.out, job.name))


def command(queue: Queue, job: Job, resume: bool = False,
            time_limit_min: float | None = None) -> list[str]:
    """The job's argv. A resumed train run gets the job's keys again (train does not save the
    overrides given with resume=), less experiment= (the saved config has it merged)."""
    if job.kind == "command":
        head, *rest = job.argv
        # `python` in a queue file means the queue's own interpreter (its venv), not PATH's.
        return [sys.executable if head in ("python", "python3") else head, *rest]
    if job.kind == "train":
        limit = job.arg("time_limit_min") if time_limit_min is None else time_limit_min
        keys = [(k, v) for k, v in job.args if k not in ("out_dir", "time_limit_min")]
        rest = [(k, v) for k, v in keys if k != "experiment"]
        head = ([("resume", run_dir(queue, job))] if resume else
                [(k, v) for k, v in keys if k == "experiment"])  # fmt: skip
        tail = [] if resume else [("out_dir", run_dir(queue, job))]
        if limit is not None:
            tail.append(("time_limit_min", float(limit)))
        words = [f"{k}={_text(v)}" for k, v in head + rest + tail]
    else:  # evaluate/export: a list repeats the key (policy=A policy=B)
        words = [f"{k}={_text(x)}" for k, v in job.args
                 for x in (v if isinstance(v, tuple) else (v,))]  # fmt: skip
    return [sys.executable, "-m", MODULES[job.kind], *words]


def shown(argv: Sequence[str]) -> str:
    """An argv as a pasteable line, the interpreter written as `python`."""
    return shlex.join(["python" if a == sys.executable else a for a in argv])


# ---------------------------------------------------------------------------------------------
# The state file and the run folders.


def state_path(queue: Queue) -> str:
    return os.path.join(queue.out, STATE_FILE)


def load_state(queue: Queue) -> dict[str, JobState]:
    """Every job's state; jobs the file does not know (new ones) are pending."""
    states = {job.name: JobState() for job in queue.jobs}
    try:
        with open(state_path(queue)) as f:
            saved = json.load(f).get("jobs", {})
    except FileNotFoundError:
        return states
    except (OSError, ValueError) as err:
        raise QueueError(f"unreadable {state_path(queue)}: {err}; move it aside to start the "
                         f"queue afresh") from None  # fmt: skip
    fields = {f.name for f in dataclasses.fields(JobState)}
    for name, entry in saved.items():
        if name in states and isinstance(entry, dict) and entry.get("status") in STATUSES:
            states[name] = JobState(**{k: v for k, v in entry.items() if k in fields})
    return states


def save_state(queue: Queue, states: Mapping[str, JobState]) -> None:
    """Atomic: a kill mid-write leaves the previous file whole."""
    os.makedirs(queue.out, exist_ok=True)
    tmp = state_path(queue) + ".tmp"
    with open(tmp, "w") as f:
        json.dump({"jobs": {n: dataclasses.asdict(s) for n, s in states.items()}}, f, indent=1)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, state_path(queue))


def has_checkpoint(folder: str) -> bool:
    """An orbax step folder (digits only: an unfinished save carries a temporary suffix)."""
    ckpt = os.path.join(folder, "checkpoints")
    return os.path.isdir(ckpt) and any(n.isdigit() for n in os.listdir(ckpt))


def _read_json(path: str) -> dict:
    try:
        with open(path) as f:
            value = json.load(f)
    except (OSError, ValueError):
        return {}
    return value if isinstance(value, dict) else {}


def target_iterations(job: Job, folder: str) -> int | None:
    """The iterations a train job asks for: its own key, else its run's config.yaml."""
    if job.arg("iterations") is not None:
        return int(job.arg("iterations"))
    import yaml

    try:
        with open(os.path.join(folder, "config.yaml")) as f:
            return int(yaml.safe_load(f)["iterations"])
    except (OSError, KeyError, TypeError, ValueError, yaml.YAMLError):
        return None


def train_outcome(job: Job, folder: str) -> tuple[str, str]:
    """(status, reason) of a train run from its folder: done, interrupted (resumable) or ''
    (no final summary)."""
    summary = _read_json(os.path.join(folder, "summary.json"))
    if not summary or summary.get("in_progress"):
        return "", ""
    reached, target = summary.get("iterations", 0), target_iterations(job, folder)
    if "stopped_by_signal" in summary:
        return "interrupted", f"stopped by {summary['stopped_by_signal']} at iteration {reached}"
    if target is not None and reached < target:  # its time limit, or a raised `iterations`
        why = "time limit" if summary.get("stopped_by_time_limit") else "stopped"
        return "interrupted", f"{why} at iteration {reached} of {target}"
    return "done", f"summary.json: finished at iteration {reached}"


@dataclasses.dataclass(frozen=True)
class Decision:
    """What an invocation does with a job: skip, done (found finished), run, resume, restart
    (a train folder without checkpoint is moved aside first)."""

    action: str
    reason: str = ""


def decide(queue: Queue, job: Job, state: JobState) -> Decision:
    if state.status == "done":
        return Decision("skip", "done")
    if job.kind != "train":
        again = state.status != "pending"
        return Decision("restart", _why_again(state)) if again else Decision("run")
    folder = run_dir(queue, job)
    status, reason = train_outcome(job, folder)
    if status == "done":
        return Decision("done", reason)
    if has_checkpoint(folder):
        return Decision("resume", reason or f"checkpoint in {folder}")
    if os.path.isdir(folder) and os.listdir(folder):
        return Decision("restart", f"{folder} has no checkpoint; moved aside")
    return Decision("run", "")


def _why_again(state: JobState) -> str:
    if state.status == "running":
        return "cut off: its queue process was killed"
    return f"{state.status}: {state.reason}" if state.reason else state.status


def move_aside(folder: str) -> str:
    k = 1
    while os.path.exists(f"{folder}.broken-{k}"):
        k += 1
    os.replace(folder, f"{folder}.broken-{k}")
    return f"{folder}.broken-{k}"


def plan_lines(queue: Queue, states: Mapping[str, JobState]) -> list[str]:
    """The dry run: one line per job, what this invocation would do and the command."""
    lines = []
    for job in queue.jobs:
        d = decide(queue, job, states[job.name])
        argv = command(queue, job, resume=d.action == "resume")
        after = f" (after {', '.join(job.after)})" if job.after else ""
        why = f" [{d.reason}]" if d.reason else ""
        lines.append(f"{d.action:<8} {job.name}{after}{why}: {shown(argv)}")
    return lines


def now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%S")
