"""The queue file's format: a YAML list of jobs, parsed and validated into a `Queue`.

    out: runs/ablation                  # state (queue_state.json) and logs/NAME.log live here
    deadline_min: 230                   # optional: no job starts after this; train is capped
    jobs:
      - name: onesided
        train: {experiment: blind_table2_onesided, num_seeds: 3, time_limit_min: 60}
      - name: score
        after: [onesided]
        evaluate: {protocol: elegance, policy: [A.npz, B.npz], name: onesided, out: D}
      - name: bench
        command: [python, benchmarks/bench.py, experiment=blind_rough]
        time_limit_min: 5

Nothing is created before a queue file is known to be good: every mistake is a QueueError
whose message is one line naming the job and key. How a queue runs and continues:
training/queue.py. Like it, this module imports no JAX.
"""

from __future__ import annotations

import dataclasses
import re
import shlex
from collections.abc import Mapping, Sequence
from typing import Any

KINDS = ("train", "evaluate", "export", "command")
JOB_KEYS = ("name", "after", "time_limit_min", *KINDS)
QUEUE_KEYS = ("out", "jobs", "deadline_min", "deadline_margin_min", "kill_grace_s",
              "on_failure")  # fmt: skip
ON_FAILURE = ("stop", "continue")
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")  # a file name in logs/ and OUT/


class QueueError(ValueError):
    """A mistake in the queue file; its message is one line naming the job and key."""


@dataclasses.dataclass(frozen=True)
class Job:
    """One validated job. `args` are key=value pairs of train/evaluate/export (a list value
    stays a tuple: train writes it as a YAML list, the others repeat the key)."""

    name: str
    kind: str
    args: tuple[tuple[str, Any], ...] = ()
    argv: tuple[str, ...] = ()  # a command job's argv
    after: tuple[str, ...] = ()
    time_limit_min: float = 0.0  # 0: none

    def arg(self, key: str, default: Any = None) -> Any:
        return next((v for k, v in self.args if k == key), default)


@dataclasses.dataclass(frozen=True)
class Queue:
    out: str
    jobs: tuple[Job, ...]  # in run order: `after` first, else the file's order
    deadline_min: float = 0.0  # from the start of each invocation; 0: none
    deadline_margin_min: float = 2.0  # a capped train job's time to save and exit
    kill_grace_s: float = 30.0  # SIGTERM to SIGKILL, for a job past its time limit
    on_failure: str = "stop"


def _number(where: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or value < 0:
        raise QueueError(f"{where}: expected a number >= 0, got {value!r}")
    return float(value)


def _flat_args(where: str, mapping: Any, prefix: str = "") -> list[tuple[str, Any]]:
    """{ppo: {num_envs: 8}} -> [("ppo.num_envs", 8)]; values are scalars or lists of them."""
    if not isinstance(mapping, Mapping):
        raise QueueError(f"{where}: expected a mapping of key: value, got {mapping!r}")
    pairs = []
    for key, value in mapping.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            pairs += _flat_args(where, value, f"{name}.")
        elif isinstance(value, list) and all(not isinstance(v, (list, Mapping)) for v in value):
            pairs.append((name, tuple(value)))
        elif value is None or isinstance(value, (str, int, float, bool)):
            pairs.append((name, value))
        else:
            raise QueueError(f"{where}: key {name!r}: expected a scalar or a list, got {value!r}")
    return pairs


def _parse_job(index: int, raw: Any) -> Job:
    if not isinstance(raw, Mapping):
        raise QueueError(f"jobs[{index}]: expected a mapping with name: and one of "
                         f"{', '.join(KINDS)}, got {raw!r}")  # fmt: skip
    name = raw.get("name")
    if not isinstance(name, str) or not _NAME.match(name):
        raise QueueError(f"jobs[{index}]: name: expected letters, digits, '_', '.', '-', got "
                         f"{name!r}")  # fmt: skip
    where = f"job {name!r}"
    unknown = [k for k in raw if k not in JOB_KEYS]
    if unknown:
        raise QueueError(f"{where}: unknown key {unknown[0]!r}; allowed: {', '.join(JOB_KEYS)}")
    kinds = [k for k in KINDS if k in raw]
    if len(kinds) != 1:
        given = f"has {' and '.join(kinds)}" if kinds else "has none"
        raise QueueError(f"{where}: exactly one of {', '.join(KINDS)} per job; it {given}")
    kind = kinds[0]
    after = raw.get("after", [])
    after = [after] if isinstance(after, str) else after
    if not isinstance(after, list) or not all(isinstance(a, str) for a in after):
        raise QueueError(f"{where}: after: expected a list of job names, got {after!r}")
    limit = _number(f"{where}: time_limit_min", raw.get("time_limit_min", 0))
    body = raw[kind]
    if kind == "command":
        argv = shlex.split(body) if isinstance(body, str) else body
        if not isinstance(argv, list) or not argv or not all(isinstance(a, str) for a in argv):
            raise QueueError(f"{where}: command: expected a list of strings (or one string), "
                             f"got {body!r}")  # fmt: skip
        return Job(name, kind, argv=tuple(argv), after=tuple(after), time_limit_min=limit)
    args = _flat_args(f"{where}: {kind}", body if body is not None else {})
    keys = [k for k, _ in args]
    if kind == "train" and "resume" in keys:
        raise QueueError(f"{where}: train: key 'resume' is the queue's own (it resumes "
                         f"interrupted runs); remove it")  # fmt: skip
    if kind == "train" and "time_limit_min" in raw:
        if "time_limit_min" in keys:
            raise QueueError(f"{where}: time_limit_min is given twice (job and train:); "
                             f"keep one")  # fmt: skip
        args.append(("time_limit_min", limit))  # train stops itself cleanly, saving
        limit = 0.0
    return Job(name, kind, args=tuple(args), after=tuple(after), time_limit_min=limit)


def run_order(jobs: Sequence[Job]) -> tuple[Job, ...]:
    """Jobs with every `after` before them, otherwise in the file's order; QueueError on an
    unknown or cyclic dependency."""
    names = {j.name for j in jobs}
    for job in jobs:
        for dep in job.after:
            if dep not in names:
                raise QueueError(f"job {job.name!r}: after: unknown job {dep!r}; jobs: "
                                 f"{', '.join(j.name for j in jobs)}")  # fmt: skip
            if dep == job.name:
                raise QueueError(f"job {job.name!r}: after: a job cannot wait for itself")
    ordered: list[Job] = []
    placed: set[str] = set()
    while len(ordered) < len(jobs):
        ready = next((j for j in jobs if j.name not in placed and set(j.after) <= placed), None)
        if ready is None:
            stuck = [j.name for j in jobs if j.name not in placed]
            raise QueueError(f"job {stuck[0]!r}: after: a cycle among {', '.join(stuck)}")
        ordered.append(ready)
        placed.add(ready.name)
    return tuple(ordered)


def parse_queue(raw: Any) -> Queue:
    """A loaded YAML document -> Queue; raises QueueError (one line)."""
    if not isinstance(raw, Mapping):
        raise QueueError(f"the queue file must be a mapping with out: and jobs:, got {raw!r}")
    unknown = [k for k in raw if k not in QUEUE_KEYS]
    if unknown:
        raise QueueError(f"unknown key {unknown[0]!r}; allowed: {', '.join(QUEUE_KEYS)}")
    out = raw.get("out")
    if not isinstance(out, str) or not out:
        raise QueueError(f"out: expected the folder for state and logs, got {out!r}")
    jobs_raw = raw.get("jobs")
    if not isinstance(jobs_raw, list) or not jobs_raw:
        raise QueueError(f"jobs: expected a non-empty list of jobs, got {jobs_raw!r}")
    jobs = [_parse_job(i, j) for i, j in enumerate(jobs_raw)]
    seen: set[str] = set()
    for job in jobs:
        if job.name in seen:
            raise QueueError(f"job {job.name!r}: name: used twice; names must be unique")
        seen.add(job.name)
    on_failure = raw.get("on_failure", "stop")
    if on_failure not in ON_FAILURE:
        raise QueueError(f"on_failure: {on_failure!r} is not one of {', '.join(ON_FAILURE)}")
    return Queue(out=out, jobs=run_order(jobs), on_failure=on_failure,
                 deadline_min=_number("deadline_min", raw.get("deadline_min", 0)),
                 deadline_margin_min=_number("deadline_margin_min",
                                             raw.get("deadline_margin_min", 2)),
                 kill_grace_s=_number("kill_grace_s", raw.get("kill_grace_s", 30)))  # fmt: skip


def load_queue(path: str) -> Queue:
    import yaml

    try:
        with open(path) as f:
            raw = yaml.safe_load(f)
    except OSError as err:
        raise QueueError(f"cannot read the queue file {path!r}: {err.strerror or err}") from None
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        line = f" line {mark.line + 1}" if mark else ""
        raise QueueError(f"{path}{line}: not valid YAML: "
                         f"{getattr(err, 'problem', None) or err}") from None  # fmt: skip
    try:
        return parse_queue(raw)
    except QueueError as err:
        raise QueueError(f"{path}: {err}") from None
