"""The `lumenforce` command line: one subcommand per job, errors as one line on stderr (exit 2)."""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path
from typing import Annotated, Any

import typer

from .errors import LumenForceError

# plain click help: paragraphs reflowed to the terminal and flags without a "<bool>" value
# (typer's rich help keeps the docstrings' line breaks)
_PLAIN_HELP: dict[str, Any] = {"rich_markup_mode": None, "no_args_is_help": True}
app = typer.Typer(add_completion=False, pretty_exceptions_enable=False,
                  help="LumenForce: guidewire contact forces from images with an inverse "
                  "beam model.", **_PLAIN_HELP)
bench_app = typer.Typer(help="Benchmarks (medians of repeated runs).", **_PLAIN_HELP)
app.add_typer(bench_app, name="bench")
db_app = typer.Typer(help="The trial database (Alembic migrations).", **_PLAIN_HELP)
app.add_typer(db_app, name="db")

ConfigOption = Annotated[Path | None, typer.Option(
    "--config", metavar="RIG.toml", help="Rig config (default: the digital twin).")]


class UsageFailure(LumenForceError):
    """A command-line input that cannot be used (missing file, invalid JSON...)."""


def _read_json(path: Path) -> Any:
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise UsageFailure(f"{path}: cannot read ({exc.strerror or exc})") from exc
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise UsageFailure(f"{path}: invalid JSON at line {exc.lineno} column {exc.colno}: "
                           f"{exc.msg}") from exc


def _write_text(path: Path, text: str) -> None:
    try:
        path.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise UsageFailure(f"{path}: cannot write ({exc.strerror or exc})") from exc


@app.command()
def solve(
    case_file: Annotated[Path, typer.Argument(metavar="CASE.json", help="Solver case (JSON).")],
    out: Annotated[Path | None, typer.Option("-o", "--out", metavar="OUT.json",
                                             help="Write the result here (default: stdout).")
                   ] = None,
) -> None:
    """Solve a beam case.

    Forward loads, pinned points and/or wall contacts in; forces, shape and stress out."""
    from .core.fem import solve_case

    result = solve_case(_read_json(case_file))
    text = json.dumps(result, indent=1)
    if out is None:
        typer.echo(text)
    else:
        _write_text(out, text + "\n")
        forces = [c["f_N"] for c in result["contact_forces"]] + [
            r["f_N"] for r in result["reactions"]]
        typer.echo(f"solved in {result['seconds'] * 1e3:.2f} ms, {result['iterations']} "
                   f"iterations; forces [N]: {', '.join(f'{f:.4f}' for f in forces) or 'none'}"
                   f" -> {out}", err=True)


@app.command("ei-from-bending")
def ei_from_bending(
    test_csv: Annotated[Path, typer.Argument(metavar="TEST.csv",
                                             help="Three-point bending tests: position_from_tip_mm,"
                                             "span_mm,force_N,deflection_mm[,trial]")],
    out: Annotated[Path, typer.Option("-o", "--out", metavar="PROFILE.csv",
                                      help="EI profile: distance_from_tip_mm,ei_Nmm2,ei_std_Nmm2,"
                                      "n_trials")],
) -> None:
    """EI profile from three-point bending tests.

    Sequential tests along the wire, EI = F S^3 / (48 delta) at each position."""
    from .io.profile_csv import run_ei_from_bending

    profile = run_ei_from_bending(test_csv, out)
    typer.echo(f"{len(profile.distance_from_tip_mm)} positions, "
               f"EI {profile.ei_mean_Nmm2.min():.1f}..{profile.ei_mean_Nmm2.max():.1f} N*mm^2 "
               f"-> {out}", err=True)


@app.command()
def analyze(
    video: Annotated[Path, typer.Argument(metavar="VIDEO",
                                          help="A video file, or a folder of numbered PNGs.")],
    config: Annotated[Path, typer.Option("--config", metavar="TRIAL.toml",
                                         help="Trial configuration.")],
    out: Annotated[Path, typer.Option("--out", metavar="DIR", help="Output folder.")],
    overlay: Annotated[Path | None, typer.Option("--overlay", metavar="OVERLAY.mp4",
                                                 help="Also write an annotated video.")] = None,
    fps: Annotated[float | None, typer.Option(help="Frame rate (for PNG folders).")] = None,
) -> None:
    """Contact forces of a recorded trial.

    Per frame: segment, measure, solve -> contacts.csv, frames.csv, summary.json, plots (and
    an overlay video)."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    from .analysis.run import analyze_video

    with Progress(TextColumn("analyzing"), BarColumn(), TextColumn("{task.completed} frames"),
                  TextColumn("{task.fields[rate]}"), TimeRemainingColumn(),
                  transient=False) as bar:
        task = bar.add_task("frames", total=None, rate="")
        started = time.perf_counter()

        def progress(done: int, total: int | None) -> None:
            elapsed = time.perf_counter() - started
            bar.update(task, completed=done, total=total,
                       rate=f"{done / elapsed:.1f} frames/s" if elapsed > 0 else "")

        summary = analyze_video(video, config, out, overlay, fps, progress,
                                warn=lambda msg: typer.echo(f"warning: {msg}", err=True))
    peak = summary.get("max_cf_N")
    typer.echo(f"{summary['frames']} frames, peak CF "
               f"{'-' if peak is None else f'{peak:.3f} N'} -> {out}", err=True)


@app.command()
def batch(
    study: Annotated[Path, typer.Argument(metavar="STUDY.toml",
                                          help="The study: its trials and the overrides "
                                          "applied to all.")],
    out: Annotated[Path, typer.Option("--out", metavar="DIR",
                                      help="Output folder: DIR/<trial>/ as analyze writes it, "
                                      "DIR/study/ the report.")],
    scheduler: Annotated[str | None, typer.Option(metavar="tcp://host:8786",
                                                  help="An existing Dask scheduler (default: "
                                                  "a local cluster).")] = None,
    workers: Annotated[int | None, typer.Option(metavar="N", help="Local cluster's worker "
                                                "processes (default: one per core).")] = None,
) -> None:
    """Re-analyse a study's trials on Dask, with a study report.

    Trials (long ones in chunks) run in parallel; a rerun does only what is missing; a
    failed trial is reported and the others go on (exit 1 if any failed)."""
    from .batch.runner import run_study

    if scheduler is not None and workers is not None:
        raise UsageFailure("--workers sizes the local cluster; with --scheduler the cluster "
                           "has its own workers")
    try:
        run = run_study(study, out, scheduler, workers, echo=lambda m: typer.echo(m, err=True))
    except KeyboardInterrupt:
        typer.echo(f"interrupted: the chunks and trials finished so far are kept in {out}; "
                   "the same command goes on from there", err=True)
        raise typer.Exit(130) from None
    done = len(run.outcomes) - len(run.failed)
    typer.echo(f"{done} of {len(run.outcomes)} trials done"
               + (f", {len(run.failed)} failed" if run.failed else "")
               + f"; {run.computed_chunks} chunks analysed, {run.kept_chunks} kept and "
               f"{len(run.finished_before)} trials finished by an earlier run -> "
               f"{out / 'study' / 'index.html'}", err=True)
    if run.failed:
        raise typer.Exit(1)


@app.command()
def calibrate(
    images: Annotated[list[Path], typer.Argument(metavar="IMAGES...",
                                                 help="Checkerboard images.")],
    board: Annotated[str, typer.Option(help="Inner corners, COLSxROWS.")] = "9x6",
    square_mm: Annotated[float, typer.Option("--square-mm", help="Square size (mm).")] = 10.0,
    out: Annotated[Path, typer.Option("-o", "--out", metavar="calib.json")] = Path("calib.json"),
) -> None:
    """Calibrate the camera from checkerboards.

    Intrinsics, distortion and the phantom-plane homography."""
    from .io.calibration_json import run_calibrate

    result = run_calibrate(list(images), board, square_mm, out)
    rms = getattr(result, "rms_px", None)
    typer.echo(f"calibrated from {len(images)} images"
               + (f", reprojection RMS {rms:.3f} px" if rms is not None else "") + f" -> {out}",
               err=True)


@app.command()
def simulate(
    phantom: Annotated[str, typer.Option(help="Phantom name (aortic-arch, bovine-arch).")
                       ] = "aortic-arch",
    scenario: Annotated[str, typer.Option(help="Scripted cannulation: rcca, rsa, lcca, lsa.")
                        ] = "rcca",
    out: Annotated[Path, typer.Option("--out", metavar="DIR", help="Output folder.")
                   ] = Path("trial"),
    fps: Annotated[float, typer.Option(help="Camera frame rate.")] = 30.0,
    mu: Annotated[float, typer.Option(help="Wire-wall friction coefficient.")] = 0.05,
    seed: Annotated[int, typer.Option(help="Sensor noise seed.")] = 0,
    lossless: Annotated[bool, typer.Option(help="Also write video_lossless.mkv (FFV1, every "
                                           "gray level kept).")] = False,
) -> None:
    """Record a scripted cannulation on the digital twin.

    A trial (video, roadmap, trial.toml, resultant.csv, robot.csv) with the simulator's
    ground truth."""
    from rich.progress import Progress, TextColumn, TimeElapsedColumn

    from .sim.trial import simulate_trial

    with Progress(TextColumn(f"simulating {scenario} in {phantom}"), TimeElapsedColumn(),
                  TextColumn("{task.fields[state]}"), transient=False) as bar:
        task = bar.add_task("trial", total=None, state="")

        def progress(frames: int, trial_s: float, insertion_mm: float) -> None:
            bar.update(task, state=f"{frames} frames, {trial_s:.1f} s of trial, "
                                   f"insertion {insertion_mm:.1f} mm")

        summary = simulate_trial(phantom, scenario, out, fps=fps, mu=mu, seed=seed,
                                 lossless=lossless, progress=progress)
    reached = "reached" if summary["reached"] else "did not reach"
    typer.echo(f"{summary['frames']} frames, {summary['duration_s']:.1f} s; {reached} "
               f"{summary['target']} -> {out}", err=True)


@app.command()
def compare(
    truth: Annotated[Path, typer.Argument(help="Ground-truth contacts (truth_contacts.csv).")],
    estimate: Annotated[Path, typer.Argument(help="Estimated contacts (contacts.csv).")],
    match_mm: Annotated[float, typer.Option(help="Largest truth-estimate distance of a match "
                                            "(mm).")] = 3.0,
) -> None:
    """Score estimated forces against a simulated truth.

    The normal-force error over matched contacts and where the two force maps peak (JSON on
    stdout)."""
    from .analysis.compare import compare_contacts, read_contacts

    if match_mm <= 0:
        raise UsageFailure(f"--match-mm must be > 0, got {match_mm}")
    result = compare_contacts(read_contacts(truth), read_contacts(estimate), match_mm)
    typer.echo(json.dumps(result.as_dict(), indent=1))


@app.command()
def serve(
    config: ConfigOption = None,
    host: Annotated[str | None, typer.Option(help="Bind address (default [server] host, "
                                             "127.0.0.1).")] = None,
    port: Annotated[int | None, typer.Option(help="Port (default [server] port, 8000).")
                    ] = None,
) -> None:
    """Run the monitoring service and dashboard.

    Live capture -> segment -> solve, trials, robot jog. With no config it runs on the
    built-in digital twin."""
    from .service.config import load_rig_config
    from .service.server import run_service

    rig = load_rig_config(config)
    if host is not None or port is not None:
        server = rig.server.model_copy(update={k: v for k, v in (("host", host), ("port", port))
                                               if v is not None})
        rig = rig.model_copy(update={"server": server})
    run_service(rig, lambda line: typer.echo(line, err=True), config)


@app.command()
def doctor(config: ConfigOption = None) -> None:
    """Check each configured device and say what to fix.

    Servo models and firmware, error status, DAQ driver and device, camera resolution and
    rate; exit 1 if any is not usable."""
    from .service.config import load_rig_config
    from .service.doctor import run_doctor

    status = run_doctor(load_rig_config(config), typer.echo)
    raise typer.Exit(status)


@db_app.command("upgrade")
def db_upgrade(
    config: ConfigOption = None,
    revision: Annotated[str, typer.Argument(help="Target revision.")] = "head",
) -> None:
    """Apply the migrations up to REVISION.

    The service also does this at start."""
    from .service.config import load_rig_config
    from .service.storage.db import upgrade_from_config

    rig = load_rig_config(config)
    reached = upgrade_from_config(rig, revision)
    typer.echo(f"{rig.database_url()}: at revision {reached or 'base (no tables)'}")


@db_app.command("downgrade")
def db_downgrade(
    revision: Annotated[str, typer.Argument(help="Target revision ('base': empty).")],
    config: ConfigOption = None,
) -> None:
    """Revert the migrations down to REVISION."""
    from .service.config import load_rig_config
    from .service.storage.db import downgrade_from_config

    rig = load_rig_config(config)
    reached = downgrade_from_config(rig, revision)
    typer.echo(f"{rig.database_url()}: at revision {reached or 'base (no tables)'}")


@app.command()
def profiles() -> None:
    """List the built-in guidewire profiles."""
    from .core.profiles import PROFILES

    for name, profile in PROFILES.items():
        ei = [row[1] for row in profile.ei_profile]
        typer.echo(f"{name}: d={profile.diameter_mm} mm, EI {min(ei):.1f}..{max(ei):.1f} N*mm^2"
                   f" ({profile.provenance}) - {profile.description}")


@bench_app.command("solver")
def bench_solver(
    repeats: Annotated[int, typer.Option(help="Solves per timing (median reported).")] = 200,
    elements: Annotated[int | None, typer.Option(help="Mesh (default: the solver default).")
                        ] = None,
    opensees: Annotated[bool, typer.Option(help="Compare with OpenSees if installed.")] = True,
) -> None:
    """Median cold and warm solve times.

    A 250 mm guidewire with 4 wall contacts (and pinned points); OpenSees for scale."""
    from .bench.solver import run_solver_bench

    run_solver_bench(repeats=repeats, elements=elements, compare_opensees=opensees,
                     echo=typer.echo)


@bench_app.command("segment")
def bench_segment(
    repeats: Annotated[int, typer.Option(help="Frames timed (median reported).")] = 50,
) -> None:
    """Median segmentation time of a 1080p frame.

    One core, with a plain 5x5 blur of the same frame for scale."""
    from .bench.segment import run_segment_bench

    run_segment_bench(repeats=repeats, echo=typer.echo)


@bench_app.command("analysis")
def bench_analysis(
    repeats: Annotated[int, typer.Option(help="Frames timed (median reported).")] = 50,
) -> None:
    """Median whole per-frame analysis of the twin's 1080p frames.

    Segment + measure + solve, warm from frame to frame, one core, with a plain 5x5 blur of
    the same frames for scale (target: within 4x)."""
    from .bench.segment import run_analysis_bench

    if repeats < 1:
        raise UsageFailure("--repeats must be positive")
    run_analysis_bench(repeats=repeats, echo=typer.echo)


@bench_app.command("service")
def bench_service(
    seconds: Annotated[float, typer.Option(help="Length of each measured window (s).")] = 10.0,
    clients: Annotated[int, typer.Option(help="Websocket clients connected.")] = 20,
    repeats: Annotated[int, typer.Option(help="Rounds of windows (0, 1 and N clients; "
                                         "medians reported).")] = 3,
    url: Annotated[str | None, typer.Option(help="ws://.../ws/live?token=... of a running "
                                            "service (default: an in-process twin).")] = None,
) -> None:
    """Frame-to-websocket latency of the service.

    On the twin at 30 FPS, 1080p: the loop rate with no client, p50/p99 with one and with N
    clients, the ratios (loop with N / with none, p99 with N / with one) and whether the
    loop holds the camera rate."""
    from .bench.service import run_service_bench

    if seconds <= 0 or clients < 1 or repeats < 1:
        raise UsageFailure("--seconds, --clients and --repeats must be positive")
    run_service_bench(typer.echo, seconds=seconds, clients=clients, url=url, repeats=repeats)


@bench_app.command("sim")
def bench_sim(
    repeats: Annotated[int, typer.Option(help="Steps timed (median reported).")] = 30,
) -> None:
    """Median simulator step plus 1080p render.

    Against the 30 FPS frame period."""
    from .bench.sim import run_sim_bench

    run_sim_bench(repeats=repeats, echo=typer.echo)


@bench_app.command("twin")
def bench_twin(
    all_trials: Annotated[bool, typer.Option("--all", help="All four cannulations in both "
                                             "phantoms (default: a ~10 min subset).")] = False,
    mu: Annotated[float, typer.Option(help="Wire-wall friction coefficient.")] = 0.05,
    seed: Annotated[int, typer.Option(help="Sensor and image noise seed.")] = 0,
    jobs: Annotated[int | None, typer.Option(help="Trials at a time (default: the cores).")
                    ] = None,
    keep: Annotated[Path | None, typer.Option(help="Keep the simulated trials and their "
                                              "analyses in this folder.")] = None,
) -> None:
    """Force fidelity of image-to-force on the twin.

    Scripted cannulations simulated, their videos analysed, the estimates scored against
    the truth by force band; with each trial's maximal CF and its jitter."""
    from .bench.twin import ALL_TRIALS, DEFAULT_TRIALS, run_twin_bench
    from .core.limits import FRICTION_MU

    if not FRICTION_MU.contains(mu):
        raise UsageFailure(f"--mu must be in {FRICTION_MU.describe()}, got {mu}")
    if jobs is not None and jobs < 1:
        raise UsageFailure(f"--jobs must be >= 1, got {jobs}")
    run_twin_bench(ALL_TRIALS if all_trials else DEFAULT_TRIALS, mu=mu, seed=seed, jobs=jobs,
                   keep=keep, echo=typer.echo)


@bench_app.command("noise")
def bench_noise(
    sigma_mm: Annotated[float, typer.Option(help="Point noise (standard deviation, mm).")] = 0.05,
    draws: Annotated[int, typer.Option(help="Noise draws per scene.")] = 40,
) -> None:
    """Wall contacts vs pinned points under noise.

    Force errors of both on the same noisy scenes."""
    from .bench.noise import run_noise_bench

    run_noise_bench(sigma_mm, draws, echo=typer.echo)


@bench_app.command("intervals")
def bench_intervals(
    draws: Annotated[int, typer.Option(min=1, max=100,
                                       help="Camera noise draws per scene.")] = 6,
) -> None:
    """The 90 % force intervals on the clean scenes.

    How many true forces they hold per force band, and how wide they are."""
    from .bench.intervals import run_interval_bench

    run_interval_bench(draws, echo=typer.echo)


@bench_app.command("batch")
def bench_batch(
    workers: Annotated[int | None, typer.Option(help="Most local workers (default: one per "
                                                "core); 1 and this many are measured.")
                       ] = None,
    trials: Annotated[int, typer.Option(min=1, help="Copies of the twin trial in the study.")
                      ] = 4,
    chunk_frames: Annotated[int, typer.Option("--chunk-frames", min=1,
                                              help="Chunk length for the chunking part.")
                            ] = 100,
    warmup_frames: Annotated[int, typer.Option("--warmup-frames", min=0,
                                               help="Warm-up frames before each border.")
                             ] = 30,
    twin_dir: Annotated[Path | None, typer.Option("--twin-dir", metavar="DIR",
                                                  help="Keep the simulated twin trial here "
                                                  "(reused when there).")] = None,
) -> None:
    """Batch scaling on a local Dask cluster against one process, and chunking's cost.

    frames/s of 1..N workers, speed-up and efficiency; chunked against one pass."""
    from .bench.batch import run_batch_bench

    run_batch_bench(workers, trials, chunk_frames, warmup_frames, twin_dir, echo=typer.echo)


@bench_app.command("convergence")
def bench_convergence() -> None:
    """Inverse reactions vs element count.

    Against the independent continuum reference."""
    from .bench.convergence import run_convergence_bench

    run_convergence_bench(echo=typer.echo)


def main() -> None:
    """Console entry point: known errors become one line on stderr and exit status 2.

    Usage errors are reported by click itself (also exit status 2)."""
    # FFmpeg inside OpenCV prints its own complaints about unreadable files to stderr; ours
    # name the file and the cause in one line instead
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")
    try:
        app()
    except (LumenForceError, ValueError) as exc:  # core validation errors name their cause
        print(f"lumenforce: error: {exc}", file=sys.stderr)
        sys.exit(2)
    except OSError as exc:  # a file or folder the command needs: name it and the cause
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"lumenforce: error: {where}{exc.strerror or exc}", file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    main()
