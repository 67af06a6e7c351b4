r"""Run a queue of jobs from a YAML file; run the same command again to continue it.

    python -m catwalk_jax.queue file=experiments/queues/elegance_ablation.yaml dry_run=true
    python -m catwalk_jax.queue file=experiments/queues/elegance_ablation.yaml

The file format: training/queue_file.py; the skip/resume rules: training/queue.py; a
walk-through: docs/gpu.md. Each job runs as a subprocess in its own process group, its output
appended to OUT/logs/NAME.log; the queue prints one line per transition and records it in
OUT/queue_state.json. SIGTERM or SIGINT to the queue is passed on to the running job as one
SIGTERM (a train job saves), the job is recorded as interrupted and the queue exits 143 / 130; a
second signal is passed on as well (a train job then aborts at once). A job past its time limit
gets SIGTERM, then SIGKILL after kill_grace_s. On Linux a job also gets SIGTERM when the queue
process dies, even by SIGKILL, so that no job keeps running unrecorded.

Exit codes: 0 every job done; 1 a job failed; 2 a mistake in the command or the queue file (one
line, nothing created); 75 not finished yet (a train run stopped by its time limit, the deadline,
jobs waiting for those): run again; 130 / 143 stopped by SIGINT / SIGTERM.
"""

from __future__ import annotations

import dataclasses
import os
import shlex
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence

from catwalk_jax import cli, cli_parse
from catwalk_jax.training import queue as tq
from catwalk_jax.training import queue_file

EXIT_FAILED = 1
EXIT_UNFINISHED = 75  # EX_TEMPFAIL: a scheduler's loop runs the queue again
POLL_S = 0.2

SPEC = cli.Spec(
    "python -m catwalk_jax.queue",
    "Run a YAML queue of train / evaluate / export / command jobs; the same command continues it.",
    keys=(
        cli.Key("file", cli.STR, required=True, metavar="QUEUE.yaml", help="the queue file"),
        cli.Key("dry_run", cli.BOOL, default=False, aliases=("dry-run",),
                help="print what each job would do (skip, done, run, resume, restart) and its "
                     "command; runs and creates nothing"),
        cli.Key("on_failure", cli.STR, default=None, choices=queue_file.ON_FAILURE,
                default_text="the file's", help="after a failed job: stop the queue, or go on "
                "with the jobs that do not wait for it (the file's on_failure, default stop)"),
    ),
    examples=("file=experiments/queues/elegance_ablation.yaml dry_run=true",
              "file=experiments/queues/elegance_ablation.yaml on_failure=continue"),
    notes="Queue file keys: out (state and logs), jobs, deadline_min, deadline_margin_min, "
          "kill_grace_s, on_failure. Job keys: name, after, time_limit_min and exactly one of "
          "train, evaluate, export (mappings of their key=value keys) or command (a list). Exit "
          "codes: 0 all done, 1 a job failed, 2 bad input, 75 not finished (run again), "
          "130 / 143 stopped by a signal.",
)  # fmt: skip


def say(job: str, text: str) -> None:
    print(f"[queue {time.strftime('%H:%M:%S')}] {job}: {text}", flush=True)


class _Signals:
    """SIGINT/SIGTERM to the queue, recorded for the wait loop to pass on."""

    def __init__(self) -> None:
        self.received: list[int] = []

    def handle(self, signum, frame) -> None:
        self.received.append(signum)

    def install(self) -> Callable[[], None]:
        previous = {s: signal.signal(s, self.handle) for s in (signal.SIGINT, signal.SIGTERM)}

        def restore() -> None:
            for signum, handler in previous.items():
                signal.signal(signum, handler)

        return restore


def _die_with_queue() -> None:
    """In the child before exec: SIGTERM when the queue dies (Linux's PR_SET_PDEATHSIG), so a
    queue killed with SIGKILL leaves no job running that the next invocation would race."""
    import ctypes

    try:
        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGTERM))
    except (OSError, AttributeError):
        pass


def _signal_group(proc: subprocess.Popen, signum: int) -> None:
    try:
        os.killpg(proc.pid, signum)  # the job's own group: a shell command's children too
    except ProcessLookupError:
        pass


@dataclasses.dataclass(frozen=True)
class Outcome:
    exit_code: int
    timed_out: bool  # ended by the queue at its time limit
    signalled: bool  # the queue was asked to stop while it ran


def run_process(argv: Sequence[str], log_path: str, header: str, limit_s: float | None,
                grace_s: float, signals: _Signals, on_start: Callable[[int], None]) -> Outcome:
    """Run one job to its end, passing on the queue's signals and enforcing `limit_s`."""
    with open(log_path, "ab") as log:
        log.write(header.encode())
        log.flush()
        proc = subprocess.Popen(list(argv), stdin=subprocess.DEVNULL, stdout=log,
                                stderr=subprocess.STDOUT, start_new_session=True,
                                preexec_fn=_die_with_queue if sys.platform == "linux" else None)
    on_start(proc.pid)
    start, forwarded, term_at, timed_out = time.monotonic(), 0, None, False
    while True:
        try:
            code = proc.wait(timeout=POLL_S)
            break
        except subprocess.TimeoutExpired:
            pass
        if len(signals.received) > forwarded:
            forwarded = len(signals.received)
            _signal_group(proc, signal.SIGTERM)
        if limit_s is not None and not timed_out and time.monotonic() - start > limit_s:
            timed_out, term_at = True, time.monotonic()
            _signal_group(proc, signal.SIGTERM)
        if term_at is not None and time.monotonic() - term_at > grace_s:
            _signal_group(proc, signal.SIGKILL)
            term_at = None
    code = 128 - code if code < 0 else code  # killed by signal N: 128 + N, as a shell reports
    return Outcome(code, timed_out, bool(signals.received))


def judge(queue: queue_file.Queue, job: queue_file.Job, outcome: Outcome) -> tuple[str, str]:
    """(status, reason) after a job's process ended."""
    code = outcome.exit_code
    if job.kind == "train" and code in (0, 130, 143):
        status, reason = tq.train_outcome(job, tq.run_dir(queue, job))
        if status:
            return status, reason
        if code:
            return "interrupted", f"exit {code} before a final summary.json"
    if outcome.timed_out:
        return "failed", f"ended at its time limit (exit {code})"
    if code == 0:
        return ("done", "") if job.kind != "train" else ("failed", "exit 0 but no summary.json")
    if outcome.signalled:
        return "interrupted", f"the queue was stopped (exit {code})"
    return "failed", f"exit code {code}"


def limits(queue: queue_file.Queue, job: queue_file.Job,
           started: float) -> tuple[bool, float | None, float | None]:
    """(may start, the queue's hard limit in seconds, a train job's capped time_limit_min).
    The deadline counts from this invocation's start: each one is a new machine's time."""
    own_s = job.time_limit_min * 60 or None
    if not queue.deadline_min:
        return True, own_s, None
    left_min = queue.deadline_min - (time.monotonic() - started) / 60
    if left_min <= queue.deadline_margin_min:
        return False, None, None
    if job.kind == "train":  # train stops itself cleanly; the margin is its chunk and save
        cap = int((left_min - queue.deadline_margin_min) * 100) / 100
        own = float(job.arg("time_limit_min") or 0)
        return True, None, cap if not own or cap < own else None
    return True, min(own_s or float("inf"), left_min * 60), None


def _wait_for_previous(job: queue_file.Job, state: tq.JobState) -> None:
    """A job recorded running whose process still exists (its queue was killed; the job got
    SIGTERM and is saving): wait, so that two processes never write one run folder."""
    path = f"/proc/{state.pid}/cmdline"
    while state.status == "running" and state.pid and os.path.exists(path):
        try:
            with open(path, "rb") as f:
                argv = [a.decode() for a in f.read().split(b"\0") if a]
        except OSError:
            return
        if shlex.join(argv) != state.command:
            return  # the pid is another process's now
        say(job.name, f"waiting for the previous attempt (pid {state.pid}) to exit")
        time.sleep(2.0)


def run_queue(queue: queue_file.Queue, states: dict[str, tq.JobState]) -> int:
    """Run every job that is not done, in order; returns the exit code."""
    os.makedirs(os.path.join(queue.out, "logs"), exist_ok=True)
    signals = _Signals()
    restore = signals.install()
    started = time.monotonic()
    failed = unfinished = False
    try:
        for job in queue.jobs:
            if signals.received:
                break
            state = states[job.name]
            decision = tq.decide(queue, job, state)
            if decision.action == "skip":
                say(job.name, "skip (done)")
                continue
            if decision.action == "done":
                state.status, state.reason, state.pid = "done", decision.reason, None
                tq.save_state(queue, states)
                say(job.name, f"done ({decision.reason})")
                continue
            waiting = [d for d in job.after if states[d].status != "done"]
            if waiting:
                unfinished = True
                say(job.name, f"waiting for {', '.join(waiting)}")
                continue
            may_start, limit_s, train_limit = limits(queue, job, started)
            if not may_start:
                unfinished = True
                say(job.name, f"left pending: under {queue.deadline_margin_min:g} min to the "
                              f"deadline")  # fmt: skip
                continue
            _wait_for_previous(job, state)
            if job.kind == "train" and decision.action == "restart":
                say(job.name, f"moved {tq.run_dir(queue, job)} aside to "
                              f"{tq.move_aside(tq.run_dir(queue, job))} (no checkpoint)")
            argv = tq.command(queue, job, resume=decision.action == "resume",
                              time_limit_min=train_limit)
            state.attempts += 1
            state.status, state.exit_code, state.ended, state.pid = "running", None, None, None
            state.started, state.reason, state.command = tq.now(), decision.reason, shlex.join(argv)
            header = (f"\n===== attempt {state.attempts} ({decision.action}) {state.started}: "
                      f"{tq.shown(argv)}\n")  # fmt: skip
            why = f" [{decision.reason}]" if decision.reason else ""
            say(job.name, f"{decision.action} (attempt {state.attempts}){why}: {tq.shown(argv)}")

            def record_pid(pid: int, state: tq.JobState = state) -> None:
                state.pid = pid
                tq.save_state(queue, states)

            log = os.path.join(queue.out, "logs", f"{job.name}.log")
            outcome = run_process(argv, log, header, limit_s, queue.kill_grace_s, signals,
                                  record_pid)  # fmt: skip
            state.status, state.reason = judge(queue, job, outcome)
            state.exit_code, state.ended, state.pid = outcome.exit_code, tq.now(), None
            tq.save_state(queue, states)
            say(job.name, state.status + (f" ({state.reason})" if state.reason else "")
                + ("" if state.status == "done" else f"; log: {log}"))
            failed |= state.status == "failed"
            unfinished |= state.status == "interrupted"
            if state.status == "failed" and queue.on_failure == "stop":
                say("queue", "stopped after a failed job (on_failure=continue goes on)")
                break
    finally:
        restore()
    if signals.received:
        return 128 + signals.received[0]
    return EXIT_FAILED if failed else EXIT_UNFINISHED if unfinished else 0


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if cli_parse.print_help(SPEC, argv):
        return 0
    try:
        args = cli_parse.parse(SPEC, argv)
        queue = queue_file.load_queue(args["file"])
        if args["on_failure"]:
            queue = dataclasses.replace(queue, on_failure=args["on_failure"])
        states = tq.load_state(queue)
    except (cli.UsageError, queue_file.QueueError) as err:
        return cli_parse.fail(err)
    if args["dry_run"]:
        found = "found" if os.path.exists(tq.state_path(queue)) else "none yet"
        print(f"queue {args['file']}: {len(queue.jobs)} jobs, out {queue.out} (state: {found})")
        print("\n".join(tq.plan_lines(queue, states)))
        return 0
    return run_queue(queue, states)


if __name__ == "__main__":
    sys.exit(main())
