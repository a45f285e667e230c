"""Command line: ``qp-bimanual demo | run | replay | bench | modes | generate-data | train |
evaluate-classifier | robots``."""

from __future__ import annotations

import argparse
import contextlib
import contextvars
import math
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import TextIO

from qp_bimanual.errors import ConfigError, QPBimanualError, TrajectoryFileError
from qp_bimanual.executors import EXECUTORS
from qp_bimanual.guards import (
    MAX_GOAL_NOISE,
    check_input_file,
    check_output_dir,
    check_output_file,
    json_text,
    parse_float,
    parse_int,
    tick_count,
)
from qp_bimanual.runs import (
    DEFAULT_CONFIDENCE_GATE,
    RunSpec,
    build_controller,
    execute,
    make_scenario,
)

# Bounds of the command-line numbers (argparse refuses anything else, NaN and inf
# included, with "argument --X: expected ..."): an absurd value is a typo, not a request.
MAX_DEMO_DURATION_S = 86_400.0  # [s] one day of simulated motion
MAX_SEED = 2**32 - 1  # seeds are 0 .. 2^32 - 1
MAX_SEEDS = 10_000  # simulated operators of one study or comparison
MAX_JOBS = 256  # worker processes or threads
MAX_OPERATORS = 10_000  # generate-data
MAX_MINUTES = 1_440.0  # [min] per generated operator (one day)
MAX_RATE_HZ = 10_000.0  # [Hz] sampling / model clock (1 Hz to 10 kHz)
MAX_SCALE = 100.0  # [-] motion scale
MAX_DISTANCE_M = 1.0  # [m] collision margin and trigger
MAX_EPOCHS = 100_000
MAX_AUGMENT = 100  # augmented copies per recording
MODEL_HELP = (
    "action classifier model: a .npz file or a packaged model's name (default: the "
    "shipped model, action_lstm_h64; action_lstm has the paper's 30 units)"
)
MAX_HIDDEN_ARGUMENT = 1 << 20  # [units] parsed; TrainConfig refuses what a model file cannot hold
MAX_SMOOTHING_ARGUMENT = 1e6  # parsed; TrainConfig refuses a λ that drowns the loss
MAX_DATA_WEIGHT = 100  # times a weighted recording is drawn per training epoch
MAX_BENCH_TICKS = 1_000_000


def _interval(lo: float, hi: float, lo_open: bool, hi_open: bool) -> str:
    return f"{'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"


def _number(
    lo: float,
    hi: float,
    unit: str = "",
    *,
    lo_open: bool = False,
    hi_open: bool = False,
    allow_inf: bool = False,
) -> Callable[[str], float]:
    """argparse ``type=``: a number in ASCII decimal notation within the interval (NaN
    never; +inf only with ``allow_inf``)."""
    where = _interval(lo, hi, lo_open, hi_open) + (f" {unit}" if unit else "")

    def parse(text: str) -> float:
        try:
            value = parse_float(text, allow_non_finite=allow_inf)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected a number in decimal notation in {where}, got {text!r}"
            ) from None
        inside = (lo < value if lo_open else lo <= value) and (
            value < hi if hi_open else value <= hi
        )
        if not (inside or (allow_inf and value == math.inf)):
            extra = " or inf" if allow_inf else ""
            raise argparse.ArgumentTypeError(f"expected a number in {where}{extra}, got {text!r}")
        return value

    parse.__name__ = "number"
    return parse


def _integer(lo: int, hi: int) -> Callable[[str], int]:
    """argparse ``type=``: an integer of ASCII digits in [lo, hi]."""

    def parse(text: str) -> int:
        try:
            value = parse_int(text)
        except ValueError:
            value = None
        if value is None or not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"expected an integer in [{lo}, {hi}], got {text!r}")
        return value

    parse.__name__ = "integer"
    return parse


def _data_weight(text: str) -> tuple[str, int]:
    """argparse ``type=``: ``PATH=N``, a --data entry and its integer weight in [1, 100]."""
    path, sep, weight = text.rpartition("=")
    if not sep or not path:
        raise argparse.ArgumentTypeError(f"expected PATH=N, got {text!r}")
    return path, _integer(1, MAX_DATA_WEIGHT)(weight)


def _data_weights(weights: Sequence[tuple[str, int]], data: Sequence[str]) -> dict[str, int]:
    """Each recording's weight (file path → N) from ``--weight PATH=N``; PATH must name
    one of the ``--data`` entries (compared as paths: ``my_task/`` is ``my_task``)."""
    from pathlib import Path

    from qp_bimanual.classifier.dataset import files_with_operators

    out: dict[str, int] = {}
    for path, weight in weights:
        entry = next((d for d in data if Path(d) == Path(path)), None)
        if entry is None:
            raise ConfigError(
                f"--weight {path}={weight}: {path!r} is not one of the --data entries {list(data)}"
            )
        for file, _ in files_with_operators([entry]):
            out[str(file)] = weight
    return out


def _class_weight(text: str) -> tuple[str, float]:
    """argparse ``type=``: ``LABEL=W``, an action label and its loss weight in (0, 100]."""
    from qp_bimanual.actions import ACTION_LABELS

    label, sep, weight = text.partition("=")
    if not sep or label not in ACTION_LABELS:
        raise argparse.ArgumentTypeError(
            f"expected LABEL=W with LABEL one of {', '.join(ACTION_LABELS)}, got {text!r}"
        )
    return label, _number(0.0, 100.0, lo_open=True)(weight)


_SEED = _integer(0, MAX_SEED)
_JOBS = _integer(1, MAX_JOBS)
_FRACTION = _number(0.0, 1.0, hi_open=True)


def _add_robot_options(p: argparse.ArgumentParser) -> None:
    from qp_bimanual.conditions import ASSIST_FAMILIES, CLASSIFIERS, CONDITIONS
    from qp_bimanual.robot import DEFAULT_ROBOT

    p.add_argument(
        "--robot",
        default=DEFAULT_ROBOT,
        help="bundled robot name (see `qp-bimanual robots`) or a .toml record "
        f"(default {DEFAULT_ROBOT})",
    )
    p.add_argument(
        "--self-collision",
        choices=("auto", "on", "off"),
        default="auto",
        help="self-collision avoidance (auto: the robot record's default)",
    )
    p.add_argument(
        "--collision-margin",
        type=_number(0.0, MAX_DISTANCE_M, "m"),
        default=None,
        help="distance kept between bodies, m",
    )
    p.add_argument(
        "--collision-trigger",
        type=_number(0.0, MAX_DISTANCE_M, "m", lo_open=True),
        default=None,
        help="pairs closer than this (m) become constraints (default: robot record)",
    )
    p.add_argument(
        "--dt", type=_number(1e-4, 0.1, "s"), default=0.01, help="control tick in s (default 0.01)"
    )
    p.add_argument(
        "--scale",
        type=_number(0.0, MAX_SCALE, lo_open=True),
        default=None,
        help="motion scale (default: robot record)",
    )
    p.add_argument(
        "--condition",
        choices=CONDITIONS,
        default="assisted",
        help="single-arm (right arm only), unassisted (two mimicry arms) or assisted "
        "(default: the classifier selects the assistance modes)",
    )
    p.add_argument(
        "--assist",
        default="all",
        help="assistance modes when assisted: all (default), none, a comma list of "
        f"{', '.join(ASSIST_FAMILIES)}, or all minus some (all,-seeking)",
    )
    p.add_argument(
        "--classifier",
        choices=CLASSIFIERS,
        default="lstm",
        help="where the action comes from: lstm (the online classifier, default) or oracle "
        "(the input's ground-truth labels)",
    )
    p.add_argument("--model", default=None, help=MODEL_HELP)
    _add_switch_margin(p)
    _add_confidence_gate(p)
    _add_hold_onset(p)
    _add_backend_options(p)


def _add_backend_options(p: argparse.ArgumentParser) -> None:
    from qp_bimanual.backends.groove import SOLVERS, VARIANTS

    p.add_argument(
        "--backend",
        choices=("qp", "groove"),
        default="qp",
        help="IK backend: qp (placo, hard limits; default) or groove (RelaxedIK-style "
        "groove-loss NLP, for comparison)",
    )
    p.add_argument(
        "--groove-solver", choices=SOLVERS, default="sqp",
        help="groove backend solver: sqp (CasADi sqpmethod + qrqp, default), ipopt, slsqp",
    )  # fmt: skip
    p.add_argument(
        "--groove-variant", choices=VARIANTS, default="bounded",
        help="groove velocity limits: bounded (hard per-tick bounds, default) or relaxedik "
        "(soft only, as upstream RelaxedIK)",
    )  # fmt: skip


def _groove_config(args: argparse.Namespace):
    from qp_bimanual.backends.groove import GrooveConfig

    return GrooveConfig(solver=args.groove_solver, variant=args.groove_variant)


def _add_switch_margin(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--switch-margin",
        type=_FRACTION,
        default=0.0,
        help="decision hysteresis: switch only when the new action's voted probability "
        "exceeds the current one's by this much (default 0: plain vote)",
    )


def _add_confidence_gate(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--confidence-gate",
        default=DEFAULT_CONFIDENCE_GATE,
        metavar="ENGAGE,RELEASE,FULL",
        help="a recognised mode engages at calibrated probability >= ENGAGE, releases "
        "below RELEASE and reaches full weight at FULL (default 0.6,0.5,0.8; 'off': engage "
        "on every recognition at full weight)",
    )


def _add_hold_onset(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--hold-onset",
        action="store_true",
        help="bring a recognised hold's hand back to where it was when the working hand "
        "started to move, not where it is when the hold is recognised: compensates the "
        "recogniser's latency (off by default; docs/assistance)",
    )


def _add_mirror_coupling(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--mirror-coupling",
        type=_number(0.0, 1.0),
        default=0.0,
        metavar="K",
        help="whenever the simulated operator keeps one hand still while the other works, "
        "the still hand makes this fraction of the working hand's motion too, mirrored "
        "(sympathetic movement; default 0: a still hand)",
    )


def _add_perturb_goals(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--perturb-goals",
        type=_number(0.0, 1000.0 * MAX_GOAL_NOISE, "mm"),
        default=0.0,
        metavar="MM",
        help="negative control: Gaussian noise of this RMS (mm, 3-D) on every engaged "
        "arm's goal position, every tick, seeded by --seed (default 0: off)",
    )


def _add_output_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--headless", action="store_true", help="no viewer; run faster than real time")
    p.add_argument("--record", metavar="HTML", help="write a self-contained HTML replay of the run")
    p.add_argument(
        "--log", metavar="CSV", help="record the run (hand input, goals, commands, diagnostics)"
    )
    p.add_argument(
        "--json", metavar="PATH", help="write the run summary as JSON to PATH ('-' = stdout)"
    )
    p.add_argument("--progress", action="store_true", help="show a progress bar")


def _run(
    args: argparse.Namespace,
    source=None,
    *,
    realtime: bool,
    meta: dict,
    scenario_name: str | None = None,
) -> int:
    """Run ``source`` (or the scenario ``scenario_name``) and print or write the
    summary."""
    summary, result = execute_run(args, source, realtime=realtime, meta=meta,
                                  scenario_name=scenario_name)  # fmt: skip
    if result is not None:
        text, human = json_text(result), _human_report(result, summary)
    else:
        text, human = summary.to_json(), summary.human()
    _emit(args.json, text, human)
    return 0


def execute_run(
    args: argparse.Namespace,
    source=None,
    *,
    realtime: bool = False,
    meta: dict | None = None,
    scenario_name: str | None = None,
):
    """Run ``source`` (or the scenario ``scenario_name``) as the options ask
    (:class:`~qp_bimanual.runs.RunSpec`), with the viewer / recorder they ask for.
    Returns the run summary and, for a scenario, its report (the ``run`` command's
    JSON)."""
    from qp_bimanual.recorder import RunRecorder

    spec = RunSpec.from_args(args)
    controller = build_controller(spec)
    sinks = []
    scenario = None
    if scenario_name is not None:
        scenario = make_scenario(spec, controller, scenario_name)
    viewer = None
    if not args.headless or args.record:
        from qp_bimanual.viewer import MeshcatViewer

        viewer = MeshcatViewer(controller.robot, record_path=args.record)
        print(f"meshcat viewer: {viewer.url}", flush=True)
        if scenario is not None:
            viewer.show_objects(scenario.objects)
        sinks.append(viewer)
    recorder = None
    try:  # the recorder is closed (sidecar: tick count, end time) however the run ends
        if args.log:
            recorder = RunRecorder(
                args.log,
                controller.robot.joint_names,
                {"robot": controller.robot.name, "dt": controller.config.dt, **(meta or {})},
            )
            sinks.append(recorder.open())
        summary, report = execute(
            spec,
            controller,
            source,
            scenario=scenario,
            sinks=tuple(sinks),
            realtime=realtime and not args.headless,
            duration=getattr(args, "duration", None),
            progress=args.progress,
        )
    finally:
        if recorder is not None:
            recorder.close()
    if viewer is not None:
        html = viewer.close()
        if html is not None:
            print(f"HTML replay written to {html}", file=sys.stderr)
    return summary, report


# With ``--json -`` the command's own stdout is redirected to stderr (so that meshcat's
# URL, progress lines and any other print cannot corrupt the document) and the JSON goes
# to the stream saved here.
_JSON_STDOUT: contextvars.ContextVar[TextIO | None] = contextvars.ContextVar(
    "json_stdout", default=None
)


@contextlib.contextmanager
def _stdout_reserved_for_json() -> Iterator[None]:
    """Everything printed to stdout goes to stderr; :func:`_write_json` uses the real
    stdout."""
    token = _JSON_STDOUT.set(sys.stdout)
    try:
        with contextlib.redirect_stdout(sys.stderr):
            yield
    finally:
        _JSON_STDOUT.reset(token)


def _write_json(json_option: str, text: str) -> None:
    """The JSON ``text`` on stdout (``-``) or into the file ``json_option`` (its missing
    folders created)."""
    if json_option == "-":
        out = _JSON_STDOUT.get() or sys.stdout
        out.write(text + "\n")
        out.flush()
        return
    path = Path(json_option)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text + "\n", encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"--json {path}: cannot write ({exc.strerror or exc})") from None


def _emit(json_option: str | None, text: str, human: str) -> None:
    """``--json -``: the JSON ``text`` on stdout; ``--json PATH``: written there, and
    the ``human`` text on stdout; no ``--json``: the human text only."""
    if json_option:
        _write_json(json_option, text)
        if json_option == "-":
            return
    print(human)


def _human_report(result: dict, summary) -> str:
    metrics = ", ".join(
        f"{k} {v:.1f}" if isinstance(v, float) else f"{k} {v}" for k, v in result["metrics"].items()
    )
    return "\n".join(
        [
            f"scenario {result['scenario']} (seed {result['seed']}, simulated operator): "
            f"{result['success']} of {result['s_max']} in {result['time_s']:.1f} s, "
            f"score {result['score']:.3f}",
            f"task metrics: {metrics}",
            summary.human(),
        ]
    )


def cmd_run(args: argparse.Namespace) -> int:
    args.duration = None
    meta = {"scenario": args.name, "seed": args.seed}
    return _run(args, realtime=not args.headless, meta=meta, scenario_name=args.name)


def cmd_study(args: argparse.Namespace) -> int:
    from qp_bimanual.executors import Executor
    from qp_bimanual.scenarios import scenario_class
    from qp_bimanual.scenarios.study import markdown, run_study

    scenario_class(args.name)  # a clear error before any worker starts
    if args.seeds < 1 or args.jobs < 1:
        raise ConfigError("--seeds and --jobs must be at least 1")
    executor = Executor(args.executor, args.jobs, args.ray_address)
    base = RunSpec(
        robot=args.robot,
        model=args.model,
        switch_margin=args.switch_margin,
        confidence_gate=args.confidence_gate,
        hold_onset=args.hold_onset,
        scale=args.scale,
        mirror_coupling=args.mirror_coupling,
        perturb_goals=args.perturb_goals,
    )
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    study = run_study(args.name, seeds, tuple(args.classifier), executor, base)
    _emit(args.json, json_text(study), markdown(study))
    return 0


def cmd_plot_study(args: argparse.Namespace) -> int:
    import json
    import statistics

    from qp_bimanual.scenarios.study import plot

    out = check_output_dir(args.out, "--out")
    out.mkdir(parents=True, exist_ok=True)
    for path in args.studies:
        check_input_file(Path(path), lambda problem, p=path: ConfigError(f"{p}: {problem}"))
        try:
            study = json.loads(Path(path).read_text(encoding="utf-8"))
            target = out / f"{Path(path).stem}.png"
            plot(study, target, f"{Path(path).stem}: {len(study['seeds'])} simulated operators")
        except (
            json.JSONDecodeError, UnicodeDecodeError, RecursionError, KeyError, TypeError,
            ValueError, AttributeError, statistics.StatisticsError,
        ) as exc:  # fmt: skip
            raise ConfigError(f"{path}: not a study's --json output ({exc!r})") from None
        print(target)
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    from qp_bimanual.compare import format_table, parse_backends, run_compare

    scenarios = tuple(name for name in args.scenarios.split(",") if name)
    backends = parse_backends(args.backends)
    result = run_compare(
        args.robot, scenarios, args.seeds, args.classifier, backends, plots=args.plots
    )
    _emit(args.json, json_text(result), format_table(result))
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    from qp_bimanual.operators import SimulatedOperatorSource

    tick_count(args.duration, args.dt, lambda problem: ConfigError(f"--duration: {problem}"))
    source = SimulatedOperatorSource(duration=args.duration, seed=args.seed)
    meta = {"source": "simulated operator", "seed": args.seed}
    return _run(args, source, realtime=True, meta=meta)


def cmd_replay(args: argparse.Namespace) -> int:
    from qp_bimanual.input.sources import ReplaySource
    from qp_bimanual.input.trajectory_file import read_trajectory

    trajectory = read_trajectory(args.file)
    # bounded before the robot loads: at most MAX_TICKS ticks (qp_bimanual.guards)
    tick_count(trajectory.duration, args.dt, lambda p: TrajectoryFileError(args.file, p))
    source = ReplaySource(trajectory, max_sample_age=args.max_sample_age)
    args.duration = None
    return _run(args, source, realtime=not args.headless, meta={"source": str(args.file)})


def cmd_ablate(args: argparse.Namespace) -> int:
    from qp_bimanual.ablation import markdown, run_ablation

    base = RunSpec(
        robot=args.robot,
        model=args.model,
        switch_margin=args.switch_margin,
        confidence_gate=args.confidence_gate,
        hold_onset=args.hold_onset,
    )
    result = run_ablation(args.paths, base, args.jobs)
    _emit(args.json, json_text(result), markdown(result))
    return 0 if result["ok"] else 1


def cmd_bench(args: argparse.Namespace) -> int:
    from qp_bimanual.bench import format_table, run_benchmarks

    results = run_benchmarks(ticks=args.ticks, robots=args.robots, seed=args.seed, model=args.model)
    _emit(args.json, json_text(results), format_table(results))
    return 0


def cmd_modes(args: argparse.Namespace) -> int:
    from qp_bimanual.modes import MODE_NAMES, format_table, run_modes, targets_met

    results = run_modes(
        args.robot,
        seed=args.seed,
        modes=args.modes or list(MODE_NAMES),
        backend=args.backend,
        groove=_groove_config(args),
    )
    _emit(args.json, json_text(results), format_table(results))
    return 0 if targets_met(results) else 1


def _noise_scaled(config_type: type, lo: float, hi: float):
    """Family B's or C's config with the low and high ends of its tremor and drift ranges
    multiplied by ``lo`` and ``hi`` (their still-hand operators stay still)."""
    base = config_type()
    return config_type(
        tremor_rms_m=(base.tremor_rms_m[0] * lo, base.tremor_rms_m[1] * hi),
        drift_rms_m=(base.drift_rms_m[0] * lo, base.drift_rms_m[1] * hi),
    )


def cmd_generate_data(args: argparse.Namespace) -> int:
    from qp_bimanual.operators.dataset import MANIFEST_NAME

    tick_count(
        args.minutes * 60.0,
        1.0 / args.rate,
        lambda problem: ConfigError(f"--minutes at --rate: {problem}"),
        "lower --minutes or --rate",
    )

    if args.family in ("b", "c"):
        if args.family == "b":
            from qp_bimanual.operators.via_point_operator import ViaPointConfig as Config
            from qp_bimanual.operators.via_point_operator import generate_dataset_b as write
        else:
            from qp_bimanual.operators.feedback_operator import FeedbackConfig as Config
            from qp_bimanual.operators.feedback_operator import generate_dataset_c as write
        paths = write(
            args.out,
            args.operators,
            args.minutes,
            args.seed,
            args.rate,
            args.jitter,
            args.drop,
            _noise_scaled(Config, *args.noise_scale),
        )
    else:
        from qp_bimanual.operators import GeneratorConfig, generate_dataset

        config = GeneratorConfig(noise_scale=tuple(args.noise_scale))
        paths = generate_dataset(
            args.out,
            args.operators,
            args.minutes,
            args.seed,
            args.rate,
            config,
            args.jitter,
            args.drop,
        )
    print(
        f"{len(paths)} simulated operators (family {args.family.upper()}) x {args.minutes:g} min "
        f"at {args.rate:g} Hz written to {args.out} (labelled CSVs, {MANIFEST_NAME})"
    )
    return 0


def cmd_train(args: argparse.Namespace) -> int:
    import dataclasses

    from qp_bimanual.classifier.augment import AugmentConfig, augment_sequences, source_recording
    from qp_bimanual.classifier.checkpoint import HIDDEN_SIZE
    from qp_bimanual.classifier.dataset import (
        files_with_operators,
        sequences_from_trajectories,
        split_by_operator,
    )
    from qp_bimanual.classifier.evaluate import evaluate_sequences
    from qp_bimanual.classifier.train import TrainConfig, train
    from qp_bimanual.features import FeatureConfig
    from qp_bimanual.input.trajectory_file import read_trajectory

    initial = None
    if args.init is not None:
        from qp_bimanual.classifier.checkpoint import load_checkpoint

        initial = load_checkpoint(args.init)
        if args.clock is not None:  # moving a trained model onto the other clock
            try:
                moved = dataclasses.replace(initial.feature_config, clock=args.clock)
            except ConfigError as exc:
                raise ConfigError(f"--clock {args.clock} with --init {args.init}: {exc}") from None
            initial = dataclasses.replace(initial, feature_config=moved)
        feature_config = initial.feature_config
        rate_hz = initial.rate_hz
        vote_floor = initial.vote_floor_s if args.vote_floor is None else args.vote_floor
        if args.hidden is not None and args.hidden != initial.weights.hidden_size:
            raise ConfigError(
                f"--hidden {args.hidden} with --init {args.init}: fine-tuning keeps the "
                f"initial model's {initial.weights.hidden_size} hidden units"
            )
        hidden = initial.weights.hidden_size
    else:
        feature_config = FeatureConfig(
            args.dominant, feature_set=args.features, clock=args.clock or "wall"
        )
        rate_hz = args.rate
        vote_floor = args.vote_floor or 0.0
        hidden = args.hidden or HIDDEN_SIZE
    # the settings are checked before any recording is read
    from qp_bimanual.actions import ACTION_LABELS

    chosen = dict(args.class_weight)
    config = TrainConfig(
        epochs=args.epochs,
        loss=args.loss,
        class_weights=tuple(chosen.get(a, 1.0) for a in ACTION_LABELS) if chosen else (),
        smoothing=args.smoothing,
        seed=args.seed,
        rate_hz=rate_hz,
        vote_floor_seconds=vote_floor,
        hidden_size=hidden,
        threads=args.threads,
        learning_rate=args.learning_rate,
    )
    augment = AugmentConfig(copies=args.augment, sympathetic_probability=args.sympathetic)
    weights = _data_weights(args.weight, args.data)
    trajectories = {
        str(path): (read_trajectory(path), operator)
        for path, operator in files_with_operators(args.data)
    }
    sequences = sequences_from_trajectories(
        [(traj, op, name) for name, (traj, op) in trajectories.items()],
        args.rate,
        feature_config,
        args.jobs,
    )
    train_set, validation, test = split_by_operator(
        sequences, args.validation_fraction, args.test_fraction, seed=args.seed
    )
    if augment.copies:
        train_set = train_set + augment_sequences(
            train_set,
            {name: traj for name, (traj, _) in trajectories.items()},
            augment,
            args.rate,
            feature_config,
            args.seed,
            args.jobs,
        )
    # A weighted folder's recordings (and their augmented copies) are cut into chunks
    # that many times per epoch, each at its own random phase.
    train_set = [s for s in train_set for _ in range(weights.get(source_recording(s.name), 1))]
    print(
        f"training on {len(train_set)} recordings ({len({s.operator for s in train_set})} "
        f"operators, {augment.copies} augmented copies each), validating on "
        f"{len({s.operator for s in validation})} operators, testing on "
        f"{len({s.operator for s in test})} held-out operators "
        f"({feature_config.feature_set} features"
        + (f", fine-tuning {args.init}" if initial is not None else "")
        + ")",
        file=sys.stderr,
    )
    checkpoint = train(
        train_set,
        validation,
        config,
        None if initial is not None else feature_config,
        progress=True,
        initial=initial,
    )
    metrics = dict(checkpoint.metrics, augmentation=dataclasses.asdict(augment))
    metrics["data"] = [str(p) for p in args.data]
    if weights:
        metrics["data_weights"] = {str(p): w for p, w in args.weight}
    if initial is not None:
        metrics["initial_model"] = str(args.init)
    if test:
        metrics["test"] = evaluate_sequences(checkpoint, test)
        metrics["test_operators"] = sorted({s.operator for s in test})
    checkpoint = dataclasses.replace(checkpoint, metrics=metrics)
    path = checkpoint.save(args.out)
    scores = checkpoint.metrics.get("test") or checkpoint.metrics["validation"]
    print(
        f"model written to {path}: core accuracy {scores['core_accuracy']:.3f}, macro-F1 "
        f"{scores['macro_f1']:.3f} on {'held-out test' if test else 'validation'} operators "
        f"(calibration temperature {checkpoint.temperature:.3f})"
    )
    return 0


def cmd_evaluate_classifier(args: argparse.Namespace) -> int:
    from qp_bimanual.classifier import evaluate as ev
    from qp_bimanual.classifier.checkpoint import DEFAULT_MODEL, load_checkpoint
    from qp_bimanual.classifier.dataset import files_with_operators, load_sequences
    from qp_bimanual.input.trajectory_file import read_trajectory

    checkpoint = load_checkpoint(args.model or DEFAULT_MODEL)
    sequences = load_sequences(args.paths, checkpoint.rate_hz, checkpoint.feature_config, args.jobs)
    metrics = ev.evaluate_recordings(checkpoint, sequences, args.switch_margin, args.by_file)
    metrics["model"] = str(args.model or DEFAULT_MODEL)
    if args.sweep:
        files = files_with_operators(args.paths)
        trajectories = [read_trajectory(path) for path, _ in files]
        operators = [operator for _, operator in files]
        metrics["sweep"] = ev.evaluate_sweep(
            checkpoint, trajectories, operators, args.switch_margin
        )
    if args.plots:
        metrics["plots"] = _evaluation_plots(args, checkpoint, sequences, metrics)
    text = json_text(metrics)
    if args.json:
        _write_json(args.json, text)
        if args.json == "-":
            return 0
    latency = metrics["onset_latency_ms"]
    print(
        f"{metrics['recordings']} recordings, {metrics['minutes']:.1f} min: frame accuracy "
        f"{metrics['frame_accuracy']:.3f}, core accuracy {metrics['core_accuracy']:.3f}, "
        f"macro-F1 {metrics['macro_f1']:.3f}, onset latency median {latency['median']:.0f} ms "
        f"(p90 {latency['p90']:.0f}), false switches {metrics['false_switches_per_min']:.2f}/min, "
        f"ECE {metrics['calibration']['ece']:.3f}"
    )
    if args.by_file:
        print("\n" + ev.by_file_table(metrics["by_file"]))
    if args.sweep:
        print("\n" + ev.sweep_table(metrics["sweep"]))
    return 0


def _evaluation_plots(args: argparse.Namespace, checkpoint, sequences, metrics: dict) -> list[str]:
    """``--plots DIR``: confusion matrices, reliability diagram and timelines (paths)."""
    from qp_bimanual.classifier.evaluate import CHANGE_MARGIN, decide
    from qp_bimanual.classifier.plots import plot_confusion, plot_reliability, plot_timeline

    out = Path(args.plots)
    out.mkdir(parents=True, exist_ok=True)
    core = f"core samples (> {CHANGE_MARGIN:g} s from a label change)"
    written = [
        plot_confusion(metrics["confusion"], out / "confusion.png", "all samples"),
        plot_confusion(metrics["core_confusion"], out / "core_confusion.png", core),
        plot_reliability(metrics["calibration"], out / "reliability.png", core),
    ]
    for k, sequence in enumerate(sequences[: args.timelines]):
        decisions = decide(checkpoint, sequence, args.switch_margin)
        written.append(plot_timeline(sequence, decisions, out / f"timeline_{k}.png"))
    return [str(path) for path in written]


def cmd_robots(args: argparse.Namespace) -> int:
    from qp_bimanual.robot import available_robots, load_description

    for name in available_robots():
        d = load_description(name)
        sc = "on" if d.self_collision.enabled else "off"
        print(
            f"{name:12s} {len(d.controlled_joints):2d} DoF  "
            f"self-collision {sc} by default  {d.urdf_path}"
        )
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="qp-bimanual",
        description="Shared-control bimanual manipulation with a constrained-QP IK (placo).",
    )
    sub = parser.add_subparsers(dest="command", required=True)

    demo = sub.add_parser("demo", help="the robot follows a simulated operator's two hands")
    _add_robot_options(demo)
    _add_output_options(demo)
    demo.add_argument(
        "--duration",
        type=_number(0.0, MAX_DEMO_DURATION_S, "s", lo_open=True),
        default=20.0,
        help="seconds of motion (default 20)",
    )
    demo.add_argument(
        "--seed", type=_SEED, default=0, help="simulated operator and motion seed (default 0)"
    )
    demo.set_defaults(func=cmd_demo)

    run = sub.add_parser("run", help="run a task scenario (simulated operator) and score it")
    run.add_argument("name", help="scenario: trash_bin, open_bottle, plates, cups, breakfast")
    _add_robot_options(run)
    _add_output_options(run)
    run.add_argument("--seed", type=_SEED, default=0, help="simulated operator and motion seed")
    _add_mirror_coupling(run)
    _add_perturb_goals(run)
    run.set_defaults(func=cmd_run)

    study = sub.add_parser(
        "study", help="a scenario's study table: every condition x classifier x seed"
    )
    study.add_argument(
        "name", help="scenario (Study 2 task: 4 variations; breakfast: 3 conditions)"
    )
    study.add_argument(
        "--seeds", type=_integer(1, MAX_SEEDS), default=10, help="simulated operators (default 10)"
    )
    study.add_argument("--first-seed", type=_SEED, default=0, help="first seed (default 0)")
    study.add_argument(
        "--classifier", nargs="+", choices=("lstm", "oracle"), default=["lstm", "oracle"],
        help="classifiers to compare (default both)",
    )  # fmt: skip
    study.add_argument(
        "--jobs", type=_JOBS, default=2,
        help="local worker processes, or the CPUs of a local Ray instance (default 2)",
    )  # fmt: skip
    study.add_argument(
        "--executor", choices=EXECUTORS, default="local",
        help="where the runs execute: local processes (default) or ray (the optional "
        "extra: pip install -e \".[ray]\")",
    )  # fmt: skip
    study.add_argument(
        "--ray-address", default=None, metavar="ADDRESS",
        help="join this running Ray cluster (auto, HOST:PORT or ray://HOST:10001; "
        "default: start a local instance); needs --executor ray",
    )  # fmt: skip
    study.add_argument("--robot", default="qpb-torso", help="robot (default qpb-torso)")
    study.add_argument("--model", default=None, help=MODEL_HELP)
    study.add_argument(
        "--scale",
        type=_number(0.0, MAX_SCALE, lo_open=True),
        default=None,
        help="motion scale (default: robot's)",
    )
    _add_switch_margin(study)
    _add_confidence_gate(study)
    _add_hold_onset(study)
    _add_mirror_coupling(study)
    _add_perturb_goals(study)
    study.add_argument(
        "--json", metavar="PATH", help="write every run's measures as JSON ('-' = stdout)"
    )
    study.set_defaults(func=cmd_study)

    plot_study = sub.add_parser(
        "plot-study", help="the paper's bar chart (score mean ± s.e. per cell) of study JSONs"
    )
    plot_study.add_argument("studies", nargs="+", help="`qp-bimanual study --json` files")
    plot_study.add_argument("--out", required=True, help="folder for NAME.png")
    plot_study.set_defaults(func=cmd_plot_study)

    compare = sub.add_parser(
        "compare", help="QP against every groove-loss solver and variant on the same scenarios"
    )
    compare.add_argument("--robot", default="qpb-torso", help="robot (default qpb-torso)")
    compare.add_argument(
        "--scenarios", default="trash_bin,open_bottle",
        help="comma list of scenarios (default trash_bin,open_bottle)",
    )  # fmt: skip
    compare.add_argument(
        "--seeds", type=_integer(1, MAX_SEEDS), default=1, help="seeds per scenario (default 1)"
    )
    compare.add_argument("--classifier", choices=("lstm", "oracle"), default="lstm")
    compare.add_argument(
        "--backends", default="all",
        help="comma list of backend labels (qp, groove-<sqp|ipopt|slsqp>-<bounded|relaxedik>); "
        "default all. The QP always runs first",
    )  # fmt: skip
    compare.add_argument("--plots", metavar="DIR", help="write latency and error plots here")
    compare.add_argument(
        "--json", metavar="PATH", help="write the comparison as JSON ('-' = stdout)"
    )
    compare.set_defaults(func=cmd_compare)

    ablate = sub.add_parser(
        "ablate",
        help="replay labelled files unassisted, LSTM-assisted, oracle-assisted and with each "
        "mode alone (oracle), with a per-folder (population) summary; exit 1 if LSTM "
        "assistance is worse than none by more than 5 %% on any metric",
    )
    ablate.add_argument("paths", nargs="+", help="labelled files or folders (SPEC section 9)")
    ablate.add_argument("--robot", default="qpb-torso", help="bundled robot or .toml record")
    ablate.add_argument("--model", default=None, help=MODEL_HELP)
    ablate.add_argument("--json", metavar="PATH", help="write the results as JSON ('-' = stdout)")
    ablate.add_argument(
        "--jobs", type=_JOBS, default=1, help="worker processes, one file each (default 1)"
    )
    _add_switch_margin(ablate)
    _add_confidence_gate(ablate)
    _add_hold_onset(ablate)
    ablate.set_defaults(func=cmd_ablate)

    replay = sub.add_parser("replay", help="drive the robot from a hand-trajectory file (CSV/NPZ)")
    replay.add_argument("file", type=Path, help="hand-trajectory file (SPEC section 9 format)")
    _add_robot_options(replay)
    _add_output_options(replay)
    replay.add_argument(
        "--max-sample-age",
        type=_number(0.0, 60.0, "s", lo_open=True, allow_inf=True),
        default=0.1,
        help="samples older than this (s) at a tick are stale and ignored (default 0.1)",
    )
    replay.set_defaults(func=cmd_replay)

    bench = sub.add_parser("bench", help="per-stage timing of the control tick (median, p99)")
    bench.add_argument(
        "--ticks", type=_integer(1, MAX_BENCH_TICKS), default=3000, help="ticks per configuration"
    )
    bench.add_argument("--robots", nargs="*", default=None, help="robots (default: all bundled)")
    bench.add_argument("--seed", type=_SEED, default=0)
    bench.add_argument("--model", default=None, help=MODEL_HELP)
    bench.add_argument(
        "--json", metavar="PATH", help="also write results as JSON ('-' = stdout only)"
    )
    bench.set_defaults(func=cmd_bench)

    modes = sub.add_parser(
        "modes",
        help="each assistance mode ON vs OFF on a simulated operator (exit 1 if a target "
        "is missed)",
    )
    modes.add_argument("--robot", default=None, help="bundled robot or .toml record")
    modes.add_argument("--modes", nargs="*", default=None, help="subset of the experiments")
    modes.add_argument("--seed", type=_SEED, default=0, help="seed of the operator's noise")
    modes.add_argument("--json", metavar="PATH", help="write results as JSON ('-' = stdout only)")
    _add_backend_options(modes)
    modes.set_defaults(func=cmd_modes)

    gd = sub.add_parser(
        "generate-data", help="labelled two-hand motion of simulated operators (SPEC section 9)"
    )
    gd.add_argument(
        "--operators", type=_integer(1, MAX_OPERATORS), required=True, help="simulated people"
    )
    gd.add_argument(
        "--family",
        choices=("a", "b", "c"),
        default="a",
        help="simulated-operator family: a = beta submovements and a macro grammar "
        "(default), b = minimum-jerk via points and an activity script "
        "(qp_bimanual.operators.via_point_operator), c = stochastic optimal feedback control "
        "and a semi-Markov task grammar (qp_bimanual.operators.feedback_operator)",
    )
    gd.add_argument(
        "--minutes",
        type=_number(0.0, MAX_MINUTES, "min", lo_open=True),
        default=3.0,
        help="per operator (default 3)",
    )
    gd.add_argument("--seed", type=_SEED, default=0)
    gd.add_argument(
        "--rate",
        type=_number(1.0, MAX_RATE_HZ, "Hz"),
        default=100.0,
        help="sampling rate, Hz (default 100)",
    )
    gd.add_argument(
        "--noise-scale",
        type=_number(0.0, MAX_SCALE),
        nargs=2,
        default=(1.0, 1.0),
        metavar=("LO", "HI"),
        help="per-operator multiplier range of tremor and rotation noise (default 1 1); "
        "with --family b, LO and HI multiply the low and high ends of family B's tremor "
        "(0-4 mm RMS) and drift (0-3 mm) ranges, so its still-hand operators stay still; "
        "with --family c, the same for family C's tremor and drift ranges",
    )
    gd.add_argument(
        "--jitter",
        type=_number(0.0, 0.5, hi_open=True),
        default=0.0,
        help="timestamp noise std, fraction of the period",
    )
    gd.add_argument("--drop", type=_FRACTION, default=0.0, help="probability of a dropped sample")
    gd.add_argument("--out", required=True, help="output folder")
    gd.set_defaults(func=cmd_generate_data)

    tr = sub.add_parser("train", help="train the action classifier on labelled recordings")
    tr.add_argument("--data", nargs="+", required=True, help="labelled files or folders")
    tr.add_argument("--out", required=True, help="model file to write (.npz)")
    tr.add_argument("--epochs", type=_integer(1, MAX_EPOCHS), default=50)
    tr.add_argument(
        "--loss",
        choices=("mse", "ce", "vote"),
        default="mse",
        help="per-step squared error (default, paper), per-step cross-entropy, or the "
        "cross-entropy of the plurality vote (what is decided on)",
    )
    tr.add_argument("--seed", type=_SEED, default=0)
    tr.add_argument("--dominant", choices=("right", "left"), default="right")
    tr.add_argument(
        "--features",
        choices=("invariant", "paper"),
        default="invariant",
        help="feature set: dimensionless invariant rows (default) or the paper's six",
    )
    tr.add_argument(
        "--clock",
        choices=("wall", "operator"),
        help="what the model clock counts: wall seconds (default for a new model) or "
        "operator time, scaled by the person's estimated tempo (invariant features only; "
        "with --init it moves the initial model onto that clock)",
    )
    tr.add_argument(
        "--vote-floor",
        type=_number(0.0, 10.0),
        metavar="SECONDS",
        help="the vote also covers every tick of this much wall time (default 0: exactly "
        "the vote window's ticks; with --init, the initial model's); on the operator clock "
        "0.3 keeps a fast person's decisions from settling sooner than on the wall clock",
    )
    tr.add_argument(
        "--hidden",
        type=_integer(1, MAX_HIDDEN_ARGUMENT),
        metavar="N",
        help="LSTM units (default 30, the paper's; with --init, the initial model's); 64 "
        "makes the online step about 1.5x as costly (benchmarks/bench_classifier.py)",
    )
    tr.add_argument(
        "--augment",
        type=_integer(0, MAX_AUGMENT),
        default=1,
        metavar="N",
        help="augmented copies per training recording: position scale x0.5-2, tempo "
        "x0.5-2, mirrored half the time (default 1; 0: none)",
    )
    tr.add_argument(
        "--sympathetic",
        type=_number(0.0, 1.0),
        default=0.5,
        metavar="P",
        help="probability that an augmented copy's holding hand moves with the working hand "
        "(mirror movement, gain 0-0.3; default 0.5; 0: off)",
    )
    tr.add_argument("--threads", type=_JOBS, default=2, help="torch CPU threads (default 2)")
    tr.add_argument(
        "--jobs", type=_JOBS, default=2, help="processes computing the features (default 2)"
    )
    tr.add_argument(
        "--rate",
        type=_number(1.0, MAX_RATE_HZ, "Hz"),
        default=100.0,
        help="model clock, Hz (default 100): recordings at any rate are resampled onto it",
    )
    tr.add_argument(
        "--weight",
        type=_data_weight,
        action="append",
        default=[],
        metavar="PATH=N",
        help="draw the recordings of --data entry PATH N times per epoch (repeatable; "
        "default 1), e.g. to give a few recordings of your own task weight beside "
        "large generated sets",
    )
    tr.add_argument(
        "--class-weight",
        type=_class_weight,
        action="append",
        default=[],
        metavar="LABEL=W",
        help="weight of that action's steps in the cross-entropy (--loss ce; repeatable; "
        "default 1), e.g. right_hand_seeking=2 for a class the model under-calls",
    )
    tr.add_argument(
        "--smoothing",
        type=_number(0.0, MAX_SMOOTHING_ARGUMENT),
        default=0.0,
        metavar="LAMBDA",
        help="weight of the truncated smoothing loss on the per-step log-probabilities "
        "(MS-TCN's, against flicker; default 0: none)",
    )
    tr.add_argument(
        "--init",
        metavar="MODEL",
        help="fine-tune this model (.npz) instead of starting from random weights; its "
        "feature set, normalisation and clock rate are kept (--features, --dominant and "
        "--rate are then ignored)",
    )
    tr.add_argument(
        "--learning-rate",
        type=_number(1e-6, 1.0),
        default=5e-3,
        help="Adam's initial step size, decayed along a cosine (default 5e-3; about 1e-3 "
        "for fine-tuning)",
    )
    tr.add_argument("--validation-fraction", type=_FRACTION, default=0.15, help="of the operators")
    tr.add_argument("--test-fraction", type=_FRACTION, default=0.15, help="of the operators")
    tr.set_defaults(func=cmd_train)

    ev = sub.add_parser(
        "evaluate-classifier", help="accuracy, F1, latency and false switches on labelled data"
    )
    ev.add_argument("paths", nargs="+", help="labelled files or folders (SPEC section 9)")
    ev.add_argument("--model", default=None, help=MODEL_HELP)
    ev.add_argument("--json", metavar="PATH", help="write the metrics as JSON ('-' = stdout)")
    ev.add_argument(
        "--plots",
        metavar="DIR",
        help="write confusion.png, core_confusion.png, reliability.png and timeline_*.png",
    )
    ev.add_argument(
        "--timelines", type=_integer(0, 1000), default=2, help="recordings to plot (default 2)"
    )
    ev.add_argument(
        "--by-file", action="store_true", help="per-recording table (JSON key 'by_file')"
    )
    ev.add_argument(
        "--jobs", type=_JOBS, default=2, help="processes computing the features (default 2)"
    )
    ev.add_argument(
        "--sweep",
        action="store_true",
        help="position x0.5-x2 and time x0.5-x2 invariance sweep (JSON key 'sweep')",
    )
    _add_switch_margin(ev)
    ev.set_defaults(func=cmd_evaluate_classifier)

    robots = sub.add_parser("robots", help="list the bundled robots")
    robots.set_defaults(func=cmd_robots)
    return parser


def _exit_on_sigterm(signum: int, frame: object) -> None:
    # Unwind normally (recorder closed, meshcat's server process stopped) instead of
    # dying on the spot and leaving an orphaned viewer server behind.
    raise SystemExit(128 + signum)


def _check_paths(args: argparse.Namespace) -> None:
    """Every output path checked before the run (a folder, or a path under a regular
    file, fails now and not after the whole run); outputs distinct from each other and
    from the input; the input a regular file (a FIFO would block forever)."""
    outputs: list[tuple[str, Path]] = []
    for attr in ("json", "log", "record"):
        value = getattr(args, attr, None)
        if value and value != "-":
            outputs.append((f"--{attr}", check_output_file(value, f"--{attr}")))
    if getattr(args, "log", None):
        check_output_file(f"{args.log}.meta.json", "--log (its .meta.json sidecar)")
    if args.command == "train":
        outputs.append(("--out", check_output_file(args.out, "--out")))
    if args.command == "generate-data":
        check_output_dir(args.out, "--out")
    if getattr(args, "plots", None):
        check_output_dir(args.plots, "--plots")
    seen: dict[str, str] = {}
    for option, path in outputs:
        key = os.path.realpath(path)
        if key in seen:
            raise ConfigError(f"{seen[key]} and {option} name the same file {path}")
        seen[key] = option
    if args.command == "replay":
        check_input_file(args.file, lambda p: TrajectoryFileError(args.file, p), "trajectory file")
        for option, path in outputs:
            if path.exists() and os.path.samefile(path, args.file):
                raise ConfigError(
                    f"{option} {path} is the input file: it would be overwritten; "
                    "write to another path"
                )


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse printed the usage error (2) or the help (0)
        return exc.code if isinstance(exc.code, int) else 2
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _exit_on_sigterm)
    json_only = getattr(args, "json", None) == "-"
    try:
        _check_paths(args)
        with _stdout_reserved_for_json() if json_only else contextlib.nullcontext():
            return args.func(args)
    except QPBimanualError as exc:
        print(f"qp-bimanual: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
