"""A mission on two feet (talos-table, icub-stand) learned from its manual profiles, 80
generations, 5 seeds, all four controllers: reached / fell / collided in Pinocchio and in a
MuJoCo replay on a real floor (issues 34 and 35).

With ``--run`` it runs, for each controller, the commands a user would::

    softprio learn MISSION --controller C --generations 80 --seed 0 --restarts 5 \\
        --init auto --workers 2 --quiet --out DIR/C
    softprio replay DIR/C/seedK --sim mujoco          # K = 0 ... 4

then reads every ``result.json`` and ``replay-mujoco.json`` under ``DIR`` and writes the table.
In Pinocchio a seed *fell* on the reason ``"fall"`` and *collided* on ``"collision"``; in MuJoCo it
fell when it did not stay up (a sole slipped or lifted by more than 1 cm, or the base left its
planned height by more than 5 cm) and collided on a contact of the cover with the table. It is
*accomplished* when the mission's success test holds (feasible, the hand within 2 cm of the goal
at the end) and, in MuJoCo, the robot stayed up. ``--init auto`` starts from the manual profile
where the mission has one for the controller (``uf-qp``, ``hqp``) and from every logit at 0
where it has none (``uf``, ``ghc``: "learned beats manual" is then "-").

    python benchmarks/standing_learn.py --mission talos-table --runs /tmp/talos --run \\
        --json benchmarks/standing_learn_talos-table.json

``--controllers uf ghc --merge benchmarks/standing_learn_talos-table.json`` learns only those and
keeps the other controllers' rows (and learn times) from the file.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import time
from pathlib import Path
from typing import Any

CONTROLLERS = ("uf", "uf-qp", "ghc", "hqp")
SEEDS = 5


def run(folder: Path, mission: str, controller: str, options: list[str]) -> float:
    """Learn and replay one controller's five seeds (``options``: ``KEY=VALUE`` controller
    options); the learn's wall time [s]."""
    out = folder / controller
    learn = ["softprio", "learn", mission, "--controller", controller, "--generations", "80"]
    learn += [arg for option in options for arg in ("--option", option)]
    learn += ["--seed", "0", "--restarts", str(SEEDS), "--init", "auto", "--workers", "2", "--quiet"]
    start = time.perf_counter()
    subprocess.run([*learn, "--out", str(out), "--overwrite"], check=True)
    wall = time.perf_counter() - start
    for k in range(SEEDS):
        replay = ["softprio", "replay", str(out / f"seed{k}"), "--sim", "mujoco"]
        subprocess.run(replay, check=True, capture_output=True)
    return wall


def outcome(run_dir: Path) -> dict[str, Any]:
    """One seed's learned and manual fitness and its outcome in both simulators."""
    result = json.loads((run_dir / "result.json").read_text())
    replay = json.loads((run_dir / "replay-mujoco.json").read_text())
    pin_run, mj_run, standing = replay["pinocchio"], replay["mujoco"], replay["standing"]
    mj_collided = mj_run.get("mesh_contact_time_s") is not None or mj_run["reason"] == "collision"
    return {
        "learned_fitness": result["fitness"],
        "learn_wall_s": result["wall_time_s"],
        "rollouts": result["evaluations"],
        "manual_fitness": result["manual_fitness"],
        "beats_manual": None if result["manual_fitness"] is None else result["fitness"] > result["manual_fitness"],
        "pinocchio": {
            "reached": bool(pin_run["reached"]),
            "fell": pin_run["reason"] == "fall",
            "collided": pin_run["reason"] == "collision",
            "miss_m": pin_run["miss_m"],
        },
        "mujoco": {
            "reached": bool(mj_run["reached"]) and bool(standing["stayed_up"]),
            "fell": not standing["stayed_up"],
            "collided": bool(mj_collided),
            "miss_m": mj_run["miss_m"],
            "sole_slip_m": max(standing["sole_slip_m"].values()),
            "sole_lift_m": max(standing["sole_lift_m"].values()),
            "base_height_gap_m": standing["base_height_gap_m"],
        },
    }


def table(rows: dict[str, list[dict[str, Any]]]) -> str:
    """The Markdown table: per controller, counts over the seeds in both simulators."""
    columns = [
        "controller", "learned beats manual", "Pinocchio: reached / fell / collided",
        "MuJoCo: reached / fell / collided", "miss [mm], Pinocchio / MuJoCo (median)", "learn [s] (median)",
    ]  # fmt: skip
    lines = ["| " + " | ".join(columns) + " |", "|---|:---:|:---:|:---:|---:|---:|"]
    for controller, seeds in rows.items():
        n = len(seeds)

        def counts(sim: str, seeds: list[dict[str, Any]] = seeds) -> str:
            return " / ".join(str(sum(s[sim][k] for s in seeds)) for k in ("reached", "fell", "collided"))

        def median(sim: str, seeds: list[dict[str, Any]] = seeds) -> float:
            values = sorted(1000.0 * s[sim]["miss_m"] for s in seeds)
            return values[len(values) // 2]

        walls = sorted(s["learn_wall_s"] for s in seeds)

        beats = "-" if seeds[0]["beats_manual"] is None else f"{sum(s['beats_manual'] for s in seeds)}/{n}"
        lines.append(
            f"| `{controller}` | {beats} | {counts('pinocchio')} of {n} | {counts('mujoco')} of {n} "
            f"| {median('pinocchio'):.1f} / {median('mujoco'):.1f} | {walls[len(walls) // 2]:.0f} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mission", default="talos-table", help="a mission with contacts")
    parser.add_argument("--runs", type=Path, required=True, help="folder of the runs (DIR/C/seedK)")
    parser.add_argument("--run", action="store_true", help="learn and replay first")
    parser.add_argument("--json", type=Path)
    parser.add_argument("--controllers", nargs="+", choices=CONTROLLERS, default=list(CONTROLLERS))
    parser.add_argument("--option", action="append", default=[], metavar="KEY=VALUE", help="a controller option")
    parser.add_argument("--merge", type=Path, help="an earlier table's JSON: the other controllers' rows from it")
    args = parser.parse_args()
    walls = {c: run(args.runs, args.mission, c, args.option) for c in args.controllers} if args.run else {}
    rows = {c: [outcome(args.runs / c / f"seed{k}") for k in range(SEEDS)] for c in args.controllers}
    if args.merge:
        earlier = json.loads(args.merge.read_text())
        rows = {c: rows.get(c) or earlier["rows"][c] for c in CONTROLLERS if c in rows or c in earlier["rows"]}
        walls = {c: walls.get(c) or earlier["learn_wall_s"][c] for c in rows}
    text = table(rows)
    print(text)
    if args.json:
        out = {"mission": args.mission, "generations": 80, "seeds": SEEDS, "learn_wall_s": walls, "rows": rows}
        out["table"] = text
        args.json.write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
