"""The ``softprio`` commands that compare and show: ``bench``, ``plot`` and ``replay`` (each imports
what it needs when it runs, so building the parser stays light)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from .errors import SoftPrioError


def cmd_bench(args: argparse.Namespace) -> int:
    """Run a benchmark suite, print and write its table; with ``--check``, compare to a baseline."""
    from rich.markup import escape

    from . import bench
    from .cli_support import check_out, controller_options
    from .cli_support import console as new_console

    suite = bench.get_suite(args.suite)
    if args.no_replay and args.replay_sims != "pybullet":
        raise SoftPrioError("--replay-sims names the simulators of the replay that --no-replay skips: give one")
    replay = () if args.no_replay else bench.replay_simulators(args.replay_sims.split(","))
    baseline = _bench_baseline(args)
    out = Path(args.out) if args.out else Path("runs") / f"bench-{suite.name}"
    check_out(out, "results.json", args.overwrite)
    if args.save_baseline:  # checked before the runs, not after them
        from .outputs import check_file

        check_file(args.save_baseline, "--save-baseline")
    restarts, generations = args.restarts, args.generations
    if baseline is not None:  # a check reruns the baseline's configuration unless told otherwise
        restarts = baseline.restarts if restarts is None else restarts
        generations = baseline.generations if generations is None else generations
    console = new_console()

    def on_run(done: int, total: int, entry: bench.Entry, record: dict) -> None:  # type: ignore[type-arg]
        if not args.quiet:
            state = "feasible" if record["feasible"] else f"infeasible ({record['reason']})"
            console.print(
                escape(
                    f"[{done:>3}/{total}] {entry.key} seed {record['seed']}: fitness {record['fitness']:.4f}, "
                    f"{state}, {record['wall_time_s']:.1f} s"
                )
            )

    result = bench.run(
        suite, restarts, generations, seed=args.seed, workers=args.workers, backend=args.backend,
        controller_options=controller_options(args), out=out, progress=on_run, replay=replay,
        scheduler=args.scheduler, missions=args.missions.split(",") if args.missions else None,
    )  # fmt: skip
    print(result.markdown(), end="")
    console.print(f"wrote {out / 'table.md'}, {out / 'table.csv'} and {out / 'results.json'}")
    if result.interrupted:
        print(
            "interrupted: the table counts only the runs that completed; no baseline saved or checked", file=sys.stderr
        )
        return 130
    if args.save_baseline:
        path = Path(args.save_baseline)
        path.parent.mkdir(parents=True, exist_ok=True)
        from .records import json_text, write_atomically

        write_atomically(path, json_text(result.to_dict()).encode())
        console.print(f"wrote baseline {path}")
    return 0 if baseline is None else _bench_check(result, baseline, args.check)


def _bench_baseline(args: argparse.Namespace) -> Any:
    """The ``--check`` baseline (``None`` without one), refused before any run when this run
    cannot be compared with it."""
    from . import bench

    if args.check and args.save_baseline and Path(args.check).resolve() == Path(args.save_baseline).resolve():
        raise SoftPrioError("--save-baseline would overwrite the baseline --check reads: name another file")
    baseline = bench.BenchResult.load(args.check) if args.check else None
    if baseline is None:
        return None
    if not baseline.rows:
        raise SoftPrioError(f"baseline {args.check} has no rows")
    if baseline.interrupted:
        raise SoftPrioError(f"baseline {args.check} is an interrupted bench: not a baseline")
    if args.seed != baseline.seed:
        raise SoftPrioError(f"baseline {args.check} ran from seed {baseline.seed}, this run from --seed {args.seed}")
    for name, given, recorded in (
        ("--restarts", args.restarts, baseline.restarts),
        ("--generations", args.generations, baseline.generations),
    ):
        if given is not None and given != recorded:
            raise SoftPrioError(f"baseline {args.check} ran {name} {recorded}, this run asks for {given}")
    return baseline


def _bench_check(result: Any, baseline: Any, where: str) -> int:
    """Print the comparison with the baseline: 0 without a regression, 1 with one."""
    from .bench import baseline as baseline_check

    diffs = baseline_check.check(result, baseline)
    failed = [d for d in diffs if not d.ok]
    print(baseline_check.diff_table(diffs))
    if failed:
        print(f"regression: {len(failed)} of {len(diffs)} checks failed against {where}", file=sys.stderr)
        return 1
    print(f"no regression against {where} ({len(diffs)} checks)")
    return 0


def cmd_plot(args: argparse.Namespace) -> int:
    """Write the PNGs of a learning run or a benchmark folder."""
    from .plots import write_plots

    paths = write_plots(args.folder, args.out)
    print(f"wrote {len(paths)} figures: " + ", ".join(str(p) for p in paths))
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    """Replay a learned profile in pybullet (or MuJoCo) beside Pinocchio and compare."""
    from rich.markup import escape
    from rich.table import Table

    from .cli_support import console as new_console
    from .replay import REPLAY_SUBSTEPS, SIMULATORS

    if args.sim not in SIMULATORS:
        raise SoftPrioError(f"--sim must be one of {', '.join(SIMULATORS)}, got {args.sim!r}")
    sim = args.sim
    substeps = REPLAY_SUBSTEPS if args.substeps is None else args.substeps
    from .outputs import check_file

    for option, target in (("--render", args.render), ("--html", args.html), ("--screenshot", args.screenshot)):
        if target:  # checked before the replay, not after it
            check_file(target, option)
    record = Path(args.folder) / ("replay.json" if sim == "pybullet" else f"replay-{sim}.json")
    check_file(record, "the replay's record")
    report = _replay_and_shoot(args, substeps)
    ref, rep = report.reference, report.replay
    table = Table(title=escape(f"replay of {args.folder}: Pinocchio vs {sim}"))
    table.add_column("quantity")
    table.add_column("Pinocchio", justify="right")
    table.add_column(sim, justify="right")
    table.add_row("fitness", f"{ref.fitness:.4f}", f"{rep.fitness:.4f}")
    table.add_row("feasible", str(ref.feasible), str(rep.feasible))
    table.add_row("reason", ref.reason or "-", rep.reason or "-")
    table.add_row(escape("end effector to its goal at the end [m]"), *(f"{m:.4f}" for m in report.miss_m))
    table.add_row("accomplished (the mission's success test)", *(str(r) for r in report.reached))
    table.add_row(
        escape("collision (sphere cover), worst margin [m]"),
        f"{ref.margins['collision']:.4f}",
        f"{rep.margins['collision']:.4f}",
    )
    for name, value in report.coal_distance_m.items():
        table.add_row(escape(f"link meshes to {name}, closest [m] (coal)"), f"{value:.4f}", "")
    shapes = "link shapes" if sim == "pybullet" else "cover spheres"
    for name, value in report.mesh_distance_m.items():
        if sim == "pybullet":
            shown = f">= {report.query_distance_m:.4f}" if value >= report.query_distance_m else f"{value:.4f}"
            table.add_row(escape(f"link shapes to {name}, closest [m] (pybullet)"), "-", shown)
        else:  # MuJoCo reports contacts, not distances apart
            shown = "no contact" if value >= report.query_distance_m else f"{value:.4f}"
            table.add_row(escape(f"cover spheres into {name}, deepest [m] ({sim})"), "-", shown)
    contact = report.mesh_contact_time_s
    table.add_row(f"{shapes} contact ({sim})", "-", "none" if contact is None else f"at {contact:.2f} s")
    table.add_row(
        escape("end-effector path difference, RMS / max [m]"), "", f"{report.path_rms_m:.4f} / {report.path_max_m:.4f}"
    )
    if report.standing is not None:
        _standing_rows(table, report.standing, sim)
    new_console().print(table)
    out = record
    from .records import json_text

    out.write_text(json_text(report.to_dict()))
    written = [str(out), *(str(p) for p in (args.render, args.html, args.screenshot) if p)]
    print("wrote " + ", ".join(written))
    return 0


def _replay_and_shoot(args: argparse.Namespace, substeps: int) -> Any:
    """The replay (:func:`~softprio_qp.replay.replay_run`) and, with ``--screenshot``, a PNG of
    its HTML page in headless Chromium (the page written beside it only when ``--html`` asks)."""
    import tempfile

    from .browser import find_chromium, screenshot
    from .replay import replay_run

    if args.screenshot and Path(args.screenshot).suffix.lower() != ".png":
        raise SoftPrioError(f"--screenshot takes a .png file, got {args.screenshot}")
    if args.screenshot and find_chromium() is None:  # before the replay, not after it
        raise SoftPrioError("--screenshot needs Chromium (chromium, chromium-browser or google-chrome on PATH)")
    with tempfile.TemporaryDirectory() as tmp:
        html = args.html or (Path(tmp) / "replay.html" if args.screenshot else None)
        report = replay_run(args.folder, substeps=substeps, render=args.render, html=html, sim=args.sim)
        if args.screenshot and html is not None:
            screenshot(html, args.screenshot)
    return report


def _standing_rows(table: Any, standing: Any, sim: str) -> None:
    """The replay's standing figures (:class:`~softprio_qp.standing.StandingReport`) as rows."""
    from rich.markup import escape

    for name in standing.sole_slip_m:
        moved = f"{standing.sole_slip_m[name]:.4f} / {standing.sole_lift_m[name]:.4f}"
        table.add_row(escape(f"{name}: slip / lift, largest [m] ({sim})"), "-", moved)
    table.add_row(escape("base height from Pinocchio's, largest [m]"), "", f"{standing.base_height_gap_m:.4f}")
    table.add_row(escape("centre-of-mass path difference, RMS [m]"), "", f"{standing.com_path_rms_m:.4f}")
    table.add_row("stayed up (soles within 1 cm, base within 5 cm)", "", "yes" if standing.stayed_up else "no")


def add_figure_commands(command: Callable[[str, str], argparse.ArgumentParser]) -> None:
    """Add ``plot`` and ``replay`` to the parser (``command(name, text)`` makes a subcommand)."""
    p_plot = command("plot", "PNG figures of a learning run (Fig. 5 panels) or of a bench folder")
    p_plot.add_argument("folder", help="a 'softprio learn' or 'softprio bench' output folder")
    p_plot.add_argument("--out", help="folder for the PNGs (default: the input folder)")
    p_plot.set_defaults(func=cmd_plot)

    p_replay = command("replay", "replay a learned profile in pybullet or MuJoCo and compare with Pinocchio")
    p_replay.add_argument("folder", help="a 'softprio learn' output folder")
    p_replay.add_argument(
        "--sim", default="pybullet", help="validation simulator: pybullet (default) or mujoco (no --render)"
    )
    p_replay.add_argument(
        "--substeps",
        type=int,
        default=None,
        help="simulator steps per control period (default: replay.REPLAY_SUBSTEPS, 4)",
    )
    p_replay.add_argument("--render", metavar="FILE.gif|FILE.png", help="draw frames offscreen (TinyRenderer)")
    p_replay.add_argument(
        "--html",
        metavar="FILE.html",
        help="write the replay as one self-contained interactive 3D page (MeshCat: meshes, obstacles, goal, "
        "trail, time slider)",
    )
    p_replay.add_argument(
        "--screenshot",
        metavar="FILE.png",
        help="a PNG of the HTML page in headless Chromium after its animation has played (needs Chromium)",
    )
    p_replay.set_defaults(func=cmd_replay)
