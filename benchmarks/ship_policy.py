"""Ship a GPU run's policy: copy it into catwalk_jax/policies/ with its provenance in the header.

A finished run folder (trained anywhere, e.g. on a GPU machine and copied back) holds
`policy.npz`, `config.yaml` and `summary.json`. This writes `NAME.npz` (the header gains the
commit the run trained and a `training` record: command, card, wall time, throughput and the
final training figures) and `NAME.yaml` (the resolved config), and refuses to overwrite either
without --overwrite. A run warm-started from a shipped file (`init_from=NAME.npz`) names it with
--continued-from: the new record keeps the old one (its commit and training record) under
`continued_from`, and `total_wall_s` and `total_env_steps` add up the whole chain.

    python benchmarks/ship_policy.py runs/blind_rough --name blind_rough \
        --commit d4a7b6b --command "python -m catwalk_jax.train experiment=blind_rough ..." \
        --shared-with vision_rough --overwrite
"""

from __future__ import annotations

import argparse
import datetime
import json
import pathlib
import re
import sys

import numpy as np

from catwalk_jax.deploy import policy_format

POLICY_DIR = pathlib.Path(__file__).resolve().parents[1] / "catwalk_jax" / "policies"
def portable_config(text: str, name: str) -> str:
    """The run's config.yaml without the training machine's paths: out_dir becomes runs/NAME,
    an absolute init_from keeps its path from catwalk_jax/ on (or its file name) and the
    compile cache folder is left out."""
    def init_from(m: re.Match) -> str:
        path = m.group(1)
        if not path.startswith("/"):
            return m.group(0)
        tail = path[path.find("catwalk_jax/"):] if "catwalk_jax/" in path else pathlib.Path(path).name
        return f"init_from: {tail}"
    text = re.sub(r"^out_dir: .*$", f"out_dir: runs/{name}", text, flags=re.M)
    # The compile cache folder is the training machine's; without the key, a user's default.
    text = re.sub(r"^compile_cache: .*\n", "", text, flags=re.M)
    return re.sub(r"^init_from: (.+)$", init_from, text, flags=re.M)


FINAL_FIGURES = {  # header key: summary.json final_metrics key
    "final_episode_return": "episode/return",
    "final_episode_length": "episode/length",
    "final_terrain_level": "env/terrain/level",
    "final_upper_share": "env/terrain/upper_share",
    "final_tracking_lin_vel_per_step": "env/reward/tracking_lin_vel",
    "final_tracking_ang_vel_per_step": "env/reward/tracking_ang_vel",
}


class ShipError(ValueError):
    """A bad argument or run folder: one line, exit 2."""


def training_record(summary: dict, command: str, shared_with: list[str], date: str) -> dict:
    final = summary.get("final_metrics", {})
    record = {
        "command": command, "card": summary.get("device"), "shared_gpu_with": shared_with,
        "wall_s": summary.get("wall_s"), "iterations": summary.get("iterations"),
        "env_steps": summary.get("env_steps"),
        "steady_env_steps_per_s": round(float(summary.get("steady_env_steps_per_s", 0.0)), 1),
    }
    if summary.get("in_progress"):  # exported by `export_every` from a run that was cut short
        record["cut_short_at_iteration"] = summary.get("iterations")
    for key, metric in FINAL_FIGURES.items():
        if metric in final:
            record[key] = round(float(final[metric]), 5)
    record["date"] = date
    return record


def chain_record(record: dict, previous_meta: dict) -> dict:
    """`record` continued from a policy whose header is `previous_meta`: the earlier training
    nests under `continued_from`, and the totals cover every run of the chain."""
    earlier = previous_meta.get("training")
    if not earlier:
        raise ShipError("the --continued-from file has no training record to continue")
    earlier = {"commit": previous_meta.get("commit"), **earlier}
    totals = {key: (record.get(key) or 0) + (earlier.get(f"total_{key}", earlier.get(key)) or 0)
              for key in ("wall_s", "env_steps")}
    return {**record, "total_wall_s": round(totals["wall_s"], 2),
            "total_env_steps": totals["env_steps"], "continued_from": earlier}


def ship(run_dir: pathlib.Path, name: str, commit: str, command: str, shared_with: list[str],
         date: str, out_dir: pathlib.Path = POLICY_DIR, overwrite: bool = False,
         continued_from: pathlib.Path | None = None) -> pathlib.Path:
    sources = {f: run_dir / f for f in ("policy.npz", "config.yaml", "summary.json")}
    missing = [str(p) for p in sources.values() if not p.is_file()]
    if missing:
        raise ShipError(f"run folder {run_dir} lacks {', '.join(missing)}")
    targets = [out_dir / f"{name}.npz", out_dir / f"{name}.yaml"]
    existing = [str(p) for p in targets if p.exists()]
    if existing and not overwrite:
        raise ShipError(f"{', '.join(existing)} already there; pass --overwrite to replace it")
    try:
        meta = policy_format.read_meta(str(sources["policy.npz"]))
    except policy_format.PolicyFileError as err:
        raise ShipError(str(err)) from None
    previous = None
    if continued_from is not None:
        try:
            previous = policy_format.read_meta(str(continued_from))
        except policy_format.PolicyFileError as err:
            raise ShipError(f"--continued-from: {err}") from None
    summary = json.loads(sources["summary.json"].read_text())
    with np.load(sources["policy.npz"]) as f:
        arrays = {k: f[k] for k in f.files}
    meta["commit"] = commit
    meta["training"] = training_record(summary, command, shared_with, date)
    if previous is not None:
        meta["training"] = chain_record(meta["training"], previous)
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode("utf-8"), np.uint8)
    out_dir.mkdir(parents=True, exist_ok=True)
    tmp = out_dir / f".{name}.npz.tmp.npz"
    np.savez(tmp, **arrays)
    tmp.replace(targets[0])
    targets[1].write_text(portable_config(sources["config.yaml"].read_text(), name))
    return targets[0]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("run_dir", type=pathlib.Path)
    parser.add_argument("--name", required=True, help="policy name, e.g. blind_rough")
    parser.add_argument("--commit", required=True, help="commit the campaign's snapshot came from")
    parser.add_argument("--command", required=True, help="the training command that ran")
    parser.add_argument("--shared-with", nargs="*", default=[], help="runs sharing the GPU")
    parser.add_argument("--date", default=datetime.date.today().isoformat())
    parser.add_argument("--out-dir", type=pathlib.Path, default=POLICY_DIR)
    parser.add_argument("--overwrite", action="store_true")
    parser.add_argument("--continued-from", type=pathlib.Path, default=None,
                        help="the policy file the run was warm-started from (init_from=)")
    args = parser.parse_args(argv)
    try:
        path = ship(args.run_dir, args.name, args.commit, args.command, args.shared_with,
                    args.date, args.out_dir, args.overwrite, args.continued_from)
    except ShipError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(f"wrote {path} ({path.stat().st_size:,} bytes) and {path.with_suffix('.yaml').name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
