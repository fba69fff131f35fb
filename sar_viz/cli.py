"""`sar-viz` command line: serve | run | replay | export | bench | benchmark | experiment | sweep |
check | generate | scenarios | policies.

Every command turns a bad scenario or bad argument into one clear line on stderr and exit
status 1 (2 for argument syntax, argparse's convention), never a traceback.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sar_viz.arguments import (
    DEFAULT_SCENARIO,
    add_listen_arguments,
    add_mpc_processes_argument,
    add_plot_arguments,
    add_policy_arguments,
    add_serve_arguments,
    plot_options,
    seed,
    seed_count,
    steps,
    with_policies,
    workers,
)
from sar_viz.planner.policies.protocol import PolicyError
from sar_viz.runs.statelog import StateLogError
from sar_viz.runs.steering import SteeringError
from sar_viz.scenario import ScenarioError, list_scenarios, load_scenario

if TYPE_CHECKING:
    from sar_viz.mission import MissionOptions

def main(argv: list[str] | None = None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ScenarioError, StateLogError, SteeringError, PolicyError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:  # an --out that cannot be created, or is in use (RunDirError)
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="sar-viz", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("serve", help="start the interactive viser server")
    add_serve_arguments(s)
    s.set_defaults(func=_cmd_serve)

    r = sub.add_parser("run", help="run one mission headless and write a run directory")
    _scenario_arg(r)
    r.add_argument("--steps", type=steps, default=None,
                   help="step limit (default: scenario's mission.max_steps)")
    r.add_argument("--seed", type=seed, default=None, help="mission seed (default: scenario's)")
    r.add_argument("--out", type=Path, default=None,
                   help="output dir (default: a fresh runs/<scenario>-s<seed>[-N])")
    r.add_argument("--overwrite", action="store_true",
                   help="replace the run an --out directory already holds")
    _ablation_args(r)
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.add_argument("--no-record", action="store_true",
                   help="do not write the state log (statelog.bin) a replay reads")
    r.add_argument("--commands", type=Path, default=None, metavar="FILE",
                   help="steer the run with a recorded session's commands.jsonl (each command "
                        "applied at its step, as the GUI did)")
    add_mpc_processes_argument(r)
    add_policy_arguments(r)
    add_plot_arguments(r)
    r.set_defaults(func=_cmd_run)

    rp = sub.add_parser("replay", help="scrub a recorded run in the browser")
    _replay_args(rp)
    rp.set_defaults(func=_cmd_replay)

    ex = sub.add_parser("export", help="write a recorded run as a static folder for any browser")
    _export_args(ex)
    ex.set_defaults(func=_cmd_export)

    b = sub.add_parser("bench", help="print speed figures of the tick and its components")
    _scenario_arg(b)
    b.add_argument("--steps", type=steps, default=200, help="mission steps (200)")
    b.add_argument("--json", action="store_true", help="print one JSON object")
    b.add_argument("--no-components", action="store_true",
                   help="skip the GP / MPC / auction / scene micro-benchmarks")
    b.add_argument("--scaling", action="store_true",
                   help="instead: the tick and its stages over areas 20/40/100/240 m and teams "
                        "4/6/12/24 (--steps each; a markdown table, or JSON with --json)")
    add_mpc_processes_argument(b)
    add_policy_arguments(b)
    b.set_defaults(func=_cmd_bench)

    e = sub.add_parser("experiment", help="the paper's comparisons over many seeds")
    _scenario_arg(e)
    e.add_argument("--seeds", type=seed_count, default=20, help="number of seeds (20)")
    e.add_argument("--steps", type=steps, default=1000, help="step limit per run (1000)")
    e.add_argument("--jobs", type=workers, default=2,
                   help="Dask LocalCluster workers (2); 1 runs in this process")
    e.add_argument("--out", type=Path, default=Path("runs/experiment"), help="output dir")
    add_plot_arguments(e)
    e.set_defaults(func=_cmd_experiment)

    w = sub.add_parser("sweep", help="a parameter sweep (sweep file) on dask.distributed")
    w.add_argument("sweep", type=Path, help="sweep file (.toml)")
    w.add_argument("--out", type=Path, default=None,
                   help="output dir (default: runs/<sweep file's stem>)")
    w.add_argument("--scheduler", default="local",
                   help="'local' (a LocalCluster on 127.0.0.1) or a scheduler address such as "
                        "tcp://HOST:8786")
    w.add_argument("--workers", type=workers, default=None,
                   help="LocalCluster worker processes (default: the cores)")
    w.add_argument("--resume", action="store_true",
                   help="continue the sweep in --out: run only the pairs not in runs.csv")
    w.add_argument("--quiet", action="store_true", help="no progress line")
    add_plot_arguments(w)
    w.set_defaults(func=_cmd_sweep)

    bm = sub.add_parser("benchmark", help="search x motion policies over scenarios: a "
                                          "leaderboard (docs/benchmark.md)")
    bm.add_argument("suite", help="suite file (.toml), or a bundled suite's name (default, quick)")
    bm.add_argument("--out", type=Path, default=None,
                    help="output dir (default: runs/benchmark-<suite's stem>)")
    bm.add_argument("--scheduler", default="local",
                    help="'local' (a LocalCluster on 127.0.0.1) or a scheduler address such as "
                         "tcp://HOST:8786")
    bm.add_argument("--workers", type=workers, default=None,
                    help="LocalCluster worker processes (default: the cores)")
    bm.add_argument("--resume", action="store_true",
                    help="continue the benchmark in --out: run only the runs not in runs.csv")
    bm.add_argument("--quiet", action="store_true", help="no progress line")
    add_plot_arguments(bm)
    bm.set_defaults(func=_cmd_benchmark)

    c = sub.add_parser("check", help="validate a scenario file and summarize it")
    c.add_argument("scenario", help="bundled scenario name or path to a .toml file")
    c.set_defaults(func=_cmd_check)

    g = sub.add_parser("generate", help="write a procedural scenario file (docs/scenarios.md)")
    _generate_args(g)
    g.set_defaults(func=_cmd_generate)

    ls = sub.add_parser("scenarios", help="list the bundled scenarios")
    ls.set_defaults(func=_cmd_scenarios)

    pol = sub.add_parser("policies", help="list the search and motion policies (built-in and "
                                          "plugins)")
    pol.set_defaults(func=_cmd_policies)
    return p


def _replay_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("run_dir", metavar="RUN_DIR",
                   help="a run directory (with statelog.bin) or a state log file")
    add_listen_arguments(p)
    p.add_argument("--steps-per-s", type=float, default=10.0,
                   help="initial playback speed in steps per second (10)")


def _export_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("run_dir", metavar="RUN_DIR",
                   help="a run directory (with statelog.bin) or a state log file")
    p.add_argument("--format", choices=EXPORT_FORMATS, default="viser",
                   help="viser: a static folder any browser plays (default); geo: GPX, GeoJSON "
                        "and GeoTIFFs for QGIS / CalTopo; mcap: one .mcap file for Foxglove "
                        "(docs/exports.md)")
    p.add_argument("--out", type=Path, required=True, metavar="DIR|FILE",
                   help="viser, geo: the folder to write (new, empty, or an earlier export of "
                        "that format); mcap: the .mcap file (new, or an earlier export)")
    p.add_argument("--every", type=steps, default=None, metavar="K",
                   help="viser: a frame every K steps (1)")
    p.add_argument("--fps", type=float, default=None,
                   help="viser: steps per second at the player's 1x (1: its clock counts steps)")
    p.add_argument("--grid-every", type=steps, default=None, metavar="G",
                   help="viser: refresh the terrain mesh at most every G steps (5)")
    p.add_argument("--step", type=int, default=None, metavar="K",
                   help="geo: the step whose belief and terrain std the GeoTIFFs hold (default: "
                        "the last recorded)")
    p.add_argument("--start-time", default=None, metavar="ISO",
                   help="geo, mcap: the absolute time of mission time 0, e.g. "
                        "2025-06-01T09:30:00Z (default 2000-01-01T00:00:00Z: a run does not "
                        "record when it started)")


EXPORT_FORMATS = ("viser", "geo", "mcap")
_EXPORT_ONLY = {"every": ("viser", 1), "fps": ("viser", 1.0), "grid_every": ("viser", 5),
                "step": ("geo", None), "start_time": ("geo mcap", None)}
"""Options of one export format each: the formats they apply to and their default."""


def _generate_args(p: argparse.ArgumentParser) -> None:
    # values are parsed by sar_viz.generate, so that a bad one (not a number, or out of range)
    # is one line naming the flag, exit status 1
    p.add_argument("--out", type=Path, required=True, metavar="FILE",
                   help="the scenario file to write (an existing one only with --force)")
    p.add_argument("--size", default="20x20", metavar="WxH",
                   help="map size in metres, each side 10..500 (20x20)")
    p.add_argument("--bipeds", default="2", metavar="N", help="bipeds (2)")
    p.add_argument("--quadrotors", default="2", metavar="N",
                   help="quadrotors (2; 1 to 24 robots in all)")
    p.add_argument("--subjects", default="2", metavar="N", help="subjects, 1..24 (2)")
    p.add_argument("--roughness", default="0.5", metavar="R",
                   help="0 (flat) .. 1: scales the hills, ridges and tilt by 2R (0.5: the "
                        "bundled scenarios' terrain)")
    p.add_argument("--wind", action="store_true",
                   help="wind zones over half of the S1 subjects (needs 2 bipeds, 1 quadrotor)")
    p.add_argument("--seed", default="0", metavar="K", help="seed of every draw (0)")
    p.add_argument("--force", action="store_true", help="replace an existing --out file")


def _scenario_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", default=DEFAULT_SCENARIO,
                   help=f"bundled scenario name or path to a .toml file ({DEFAULT_SCENARIO})")


def _ablation_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--no-conflict-resolution", action="store_true",
                   help="ablation: skip the consensus phase of the auction")
    p.add_argument("--no-traversability", action="store_true",
                   help="ablation: drop the traversability score S_t")
    p.add_argument("--no-slope-cost", action="store_true",
                   help="ablation: drop the lateral-slope cost from the MPC")
    p.add_argument("--wind", choices=("on", "off"), default=None,
                   help="force wind (O_E1) at every subject on or off (default: scenario zones)")


def _options(args: argparse.Namespace) -> MissionOptions:
    from sar_viz.mission import MissionOptions

    return MissionOptions(
        conflict_resolution=False if args.no_conflict_resolution else None,
        traversability=False if args.no_traversability else None,
        slope_cost=False if args.no_slope_cost else None,
        wind=None if args.wind is None else args.wind == "on",
    )


def _cmd_scenarios(args: argparse.Namespace) -> int:
    rows = list_scenarios()
    width = max(len(name) for name, _ in rows)
    for name, description in rows:
        print(f"{name:<{width}}  {description}")
    return 0


def _cmd_policies(args: argparse.Namespace) -> int:
    from sar_viz.planner.policies import registry

    for role in ("search", "motion"):
        infos = registry.policies(role)
        width = max(len(p.name) for p in infos)
        print(f"{role} policies ([planner] {role} = NAME, --{role} NAME):")
        for p in infos:
            default = (registry.DEFAULT_SEARCH if role == "search"
                       else registry.DEFAULT_MOTION)
            default = " (default)" if p.name == default else ""
            print(f"  {p.name:<{width}}  {p.description()}{default}  [{p.origin}]")
    return 0


def _cmd_check(args: argparse.Namespace) -> int:
    from sar_viz.supervisor.scltl import compile_scltl

    # load_scenario runs every check `run` and `serve` rely on (field rules and bounds, the
    # relations between fields, every formula compiled): "ok" means the mission will build.
    sc = load_scenario(args.scenario)
    kinds = {k: len(sc.robots_of(k)) for k in ("biped", "quadrotor")}
    print(f"{sc.source}: ok")
    print(f"  {sc.name}: {sc.description}")
    print(f"  map {sc.map.size_m[0]:g} x {sc.map.size_m[1]:g} m, R = {sc.map.rescue_xy_m}")
    if sc.map.crs is not None:
        from sar_viz.geo.frame import GeoFrame

        frame = GeoFrame.of(sc.map)
        assert frame is not None  # the loader checked the crs and the corner
        lon, lat = frame.to_lonlat((0.0, 0.0))
        print(f"  geo-referenced: {sc.map.crs}, corner (0, 0) at easting "
              f"{frame.origin[0]:.1f} m, northing {frame.origin[1]:.1f} m "
              f"(lon {lon:.6f}, lat {lat:.6f}); x east, y north")
    print(f"  team: {kinds['biped']} bipeds, {kinds['quadrotor']} quadrotors "
          f"({', '.join(r.id for r in sc.robots)})")
    print("  subjects: " + (", ".join(f"{s.id} [{s.formula}]" for s in sc.subjects) or "none"))
    print("  formulas: " + ", ".join(f"{name} ({len(compile_scltl(text).states)} states)"
                                     for name, text in sc.formulas.items())
          + " over " + ", ".join(p.name for p in sc.subject_propositions))
    if sc.mission.formula.strip():  # docs/missions.md
        states = len(compile_scltl(sc.mission.formula,
                                   known_atoms=[p.name for p in sc.propositions]).states)
        print(f"  mission: {sc.mission.formula} ({states} states) over "
              + ", ".join(f"{p.name} ({p.predicate} "
                          f"{p.observation + ' at ' if p.observation else ''}"
                          f"{p.region or p.subject or p.item})" for p in sc.propositions)
              + f"; regions {', '.join(r.name for r in sc.regions)}")
    print(f"  planner: search {sc.planner.search}, motion {sc.planner.motion}")
    env = sc.environment
    if env.wind_areas or env.no_go_areas:
        print(f"  areas: {len(env.wind_areas)} wind, {len(env.no_go_areas)} no-go")
    print(f"  wind zones: {len(sc.environment.wind_zones)}; MPC N={sc.mpc.horizon}, "
          f"D={sc.mpc.step_s:g} s; T={sc.assignment.n_candidates}, "
          f"M={sc.assignment.n_ellipse_samples}")
    return 0


def _cmd_generate(args: argparse.Namespace) -> int:
    from sar_viz.generate import GenerateError, generate_scenario, options_from_flags
    from sar_viz.runs.files import SaveFolder
    from sar_viz.scenario import scenario_from_text

    try:
        options = options_from_flags(size=args.size, bipeds=args.bipeds,
                                     quadrotors=args.quadrotors, subjects=args.subjects,
                                     roughness=args.roughness, wind=args.wind, seed=args.seed)
        text = generate_scenario(options)
    except GenerateError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    out: Path = args.out
    if out.name in ("", ".", ".."):
        print(f"error: --out {out}: expected a file name, got a folder", file=sys.stderr)
        return 1
    sc = scenario_from_text(text, source=str(out), default_name=out.stem)  # what check will say
    try:
        # a fresh file renamed into place: an existing file (or a link) is never written through
        SaveFolder(out.parent).write_file(out.name, text, overwrite=args.force)
    except FileExistsError:
        print(f"error: --out {out}: the file exists (left as it was); pass --force to replace "
              "it", file=sys.stderr)
        return 1
    except (OSError, ValueError) as exc:  # a folder, a link or a FIFO in its place, ...
        print(f"error: --out {out}: {exc} (nothing was written)", file=sys.stderr)
        return 1
    print(f"wrote {out}: {sc.description}")
    return 0


def _cmd_run(args: argparse.Namespace) -> int:
    from sar_viz.runs.rundir import fresh_run_dir
    from sar_viz.runs.runner import run_mission

    sc = with_policies(load_scenario(args.scenario), args.search, args.motion)
    seed = sc.seed if args.seed is None else args.seed
    commands = []
    if args.commands is not None:
        from sar_viz.runs.command_log import read_commands

        commands = read_commands(args.commands)
    out = args.out or fresh_run_dir(Path("runs") / f"{sc.name}-s{seed}")
    summary = run_mission(sc, seed, _options(args), out, steps=args.steps,
                          progress=not args.quiet, overwrite=args.overwrite,
                          record=not args.no_record, commands=commands,
                          mpc_processes=args.mpc_processes, plots=plot_options(args))
    done = "complete" if summary.mission_complete else "not complete"
    state = f" (interrupted by {summary.stop_signal})" if summary.interrupted else ""
    print(f"{summary.steps_run} steps, mission {done}{state}; wrote {out}")
    for sid, info in summary.subjects.items():
        print(f"  {sid}: {subject_outcome(info, summary.steps_run, summary.interrupted)}")
    if summary.terrain_std_reduction is not None:
        print(f"  terrain std reduction: {100 * summary.terrain_std_reduction:.1f} %")
    if summary.interrupted:
        return 128 + int(signal.Signals[summary.stop_signal or "SIGINT"])
    return 0


_RESCUERS = {"quadrotor": "a quadrotor", "biped": "the bipeds"}


def subject_outcome(info: dict[str, Any], steps_run: int, interrupted: bool = False) -> str:
    """What happened to a subject in a run, from its summary.json entry: only what is true
    ("found at step 38, not rescued (run stopped at step 60)", "not found (...)")."""
    stopped = f"run {'interrupted' if interrupted else 'stopped'} at step {steps_run}"
    found, picked = info.get("found_step"), info.get("picked_up_step")
    rescued, by = info.get("rescued_step"), info.get("rescued_by")
    if found is None:
        return f"not found ({stopped})"
    text = f"found at step {found}"
    if rescued is not None:
        who = f" by {_RESCUERS.get(str(by), by)}" if by else ""
        return f"{text}, rescued at step {rescued}{who}"
    if picked is not None:
        text += f", picked up at step {picked}"
    if info.get("unsatisfiable"):
        return f"{text}, cannot be rescued under the environment observed ({stopped})"
    return f"{text}, not rescued ({stopped})"


def _cmd_bench(args: argparse.Namespace) -> int:
    from sar_viz.runs.runner import bench_mission

    if args.scaling:
        from sar_viz.benchmarks import scaling

        rows = scaling.run(args.steps, mpc_processes=args.mpc_processes)
        print(json.dumps(rows) if args.json else scaling.format_table(rows))
        return 0
    sc = with_policies(load_scenario(args.scenario), args.search, args.motion)
    result = bench_mission(sc, steps=args.steps, mpc_processes=args.mpc_processes)
    result["search"], result["motion"] = sc.planner.search, sc.planner.motion
    if not args.no_components:
        from sar_viz.benchmarks import run_components

        result["components"] = run_components(quick=False,
                                               extra={"scene": "sar_viz.app.bench.scene"})
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"{sc.name} (search {sc.planner.search}, motion {sc.planner.motion}): {args.steps} "
          f"steps, {result['steps_per_s']:.1f} steps/s, "
          f"{result['n_terrain_points']} terrain points at the end")
    print(f"  {'stage':<10} {'p50 ms':>8} {'p99 ms':>8}")
    for name, fig in [*result["stages"].items(), ("tick", result["tick"])]:
        print(f"  {name:<10} {fig['p50_ms']:8.2f} {fig['p99_ms']:8.2f}")
    print(f"  mpc_processes: {result['mpc_processes']} ({result['mpc_processes_reason']})")
    print(f"  MPC block shapes (bipeds+quadrotors) compiled: "
          f"{', '.join(result['mpc_compiled_shapes']) or 'none'}; in CasADi's virtual machine: "
          f"{', '.join(result['mpc_vm_shapes']) or 'none'} (SAR_VIZ_MPC_COMPILE, docs/speed.md)")
    if result.get("mpc_ipopt_shapes"):
        print(f"  MPC block shapes solved with IPOPT: {', '.join(result['mpc_ipopt_shapes'])} "
              f"(mpc.ipopt_from_bipeds, docs/choices.md)")
    print(f"  belief map in a helper process: {'yes' if result['belief_process'] else 'no'}")
    for key in ("tick_p50_ms_at_100", "tick_p50_ms_at_end", "tick_growth_ratio", "peak_rss_mb",
                "helper_peak_rss_mb", "belief_helper_peak_rss_mb"):
        if key in result:
            print(f"  {key}: {result[key]:.3f}")
    for comp, figs in result.get("components", {}).items():
        print(f"  [{comp}]")
        for k, v in figs.items():
            print(f"    {k}: {v:.3f}" if isinstance(v, float) else f"    {k}: {v}")
    return 0


def _cmd_experiment(args: argparse.Namespace) -> int:
    from sar_viz.sweeps.experiment import run_experiment
    from sar_viz.sweeps.sweep import ExperimentError

    sc = load_scenario(args.scenario)
    try:
        table = run_experiment(sc, seeds=args.seeds, steps=args.steps, jobs=args.jobs,
                               out=args.out, plots=plot_options(args))
    except ExperimentError as exc:
        print(f"error: experiment: {exc}", file=sys.stderr)
        return 1
    print(table)
    print(f"wrote {args.out}")
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    from sar_viz.sweeps.sweep import load_sweep, preflight, run_sweep, stop_signals

    sweep = load_sweep(args.sweep)  # every key and cell checked before anything starts
    out = args.out or Path("runs") / args.sweep.stem
    preflight(sweep, out, args.resume)  # the output dir too, before a cluster is started
    from sar_viz.sweeps.dask_backend import DaskBackend  # Dask (~1 s) only for a good file
    if args.scheduler != "local" and args.workers is not None:
        print("note: --workers is for the local cluster; the scheduler's workers are used",
              file=sys.stderr)
    with stop_signals() as stop, DaskBackend(args.scheduler, workers=args.workers) as backend:
        report = run_sweep(sweep, out, backend, resume=args.resume, progress=not args.quiet,
                           stop=stop, plots=plot_options(args))
    s = report.stats
    state = f"; interrupted by {stop.signal_name}, --resume continues" if report.interrupted \
        else ""
    names = ["runs.csv"] + [p.name for p in report.written if p.parent == out]
    names += ["plots/"] if any(p.parent != out for p in report.written) else []
    print(f"{s.done} runs ({s.failed} failed) of {report.total}, {report.already} already in "
          f"the table{state}; wrote {out}: {', '.join(names)}")
    return stop.exit_status if report.interrupted else 0


def _cmd_benchmark(args: argparse.Namespace) -> int:
    import shlex

    from sar_viz.sweeps.benchmark.run import preflight, run_benchmark
    from sar_viz.sweeps.benchmark.suite import load_suite
    from sar_viz.sweeps.sweep import stop_signals

    suite = load_suite(args.suite)  # every key, scenario and cell checked before anything starts
    out = args.out or Path("runs") / f"benchmark-{Path(args.suite).stem}"
    preflight(out, args.resume)  # the output dir too, before a cluster is started
    from sar_viz.sweeps.dask_backend import DaskBackend  # Dask (~1 s) only for a good file
    if args.scheduler != "local" and args.workers is not None:
        print("note: --workers is for the local cluster; the scheduler's workers are used",
              file=sys.stderr)
    where = ["--scheduler", args.scheduler] if args.scheduler != "local" else \
        ["--workers", str(args.workers)] if args.workers is not None else []
    command = shlex.join(["sar-viz", "benchmark", args.suite, "--out", str(out), *where])
    with stop_signals() as stop, DaskBackend(args.scheduler, workers=args.workers) as backend:
        report = run_benchmark(suite, out, backend, resume=args.resume, progress=not args.quiet,
                               stop=stop, plots=plot_options(args), command=command)
    s = report.stats
    state = f"; interrupted by {stop.signal_name}, --resume continues" if report.interrupted \
        else ""
    print(f"{s.done} runs ({s.failed} failed) of {report.total}, {report.already} already in "
          f"the table{state}; wrote {out}: runs.csv, leaderboard.csv, leaderboard.md, plots/")
    return stop.exit_status if report.interrupted else 0


def _cmd_replay(args: argparse.Namespace) -> int:
    from sar_viz.app.replay.replay_app import run_replay

    return run_replay(args)


def _cmd_export(args: argparse.Namespace) -> int:
    for name, (formats, default) in _EXPORT_ONLY.items():
        if getattr(args, name) is None:
            setattr(args, name, default)
        elif args.format not in formats.split():
            flag = "--" + name.replace("_", "-")
            print(f"error: {flag} is an option of --format {' / '.join(formats.split())}, "
                  f"not {args.format}", file=sys.stderr)
            return 1
    if args.format == "viser":
        from sar_viz.app.replay.export import run_export

        return run_export(args)
    from sar_viz.runs.export_formats import run_export_format

    return run_export_format(args)


def _cmd_serve(args: argparse.Namespace) -> int:
    from sar_viz.app.server import ServeError, run_serve

    args.scenario = args.scenario or [DEFAULT_SCENARIO]
    for name in args.scenario:  # fail early, with a clear message, before starting anything
        with_policies(load_scenario(name), args.search, args.motion)
    try:
        return run_serve(args)  # 0 after Ctrl-C, SIGTERM or SIGHUP (docs/commands.md)
    except ServeError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    raise SystemExit(main())
