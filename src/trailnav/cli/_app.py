"""The typer app and its command groups. Command modules in this package import these and add commands.

Each file in ``trailnav/cli/`` (other than this one) holds the commands of one area and is imported by
``trailnav.cli`` at start-up, so adding a command never means editing a shared file.
"""

import typer

app = typer.Typer(
    name="trailnav",
    help=(
        "Autonomous trail-following for drones (Smolyanskiy et al., IROS 2017, after NVIDIA redtail).\n\n"
        "Start here: `trailnav demo` runs the main job on built-in defaults; `trailnav predict IMAGE` runs "
        "TrailNet on a photo; `trailnav model list` shows the networks. Every command has --help."
    ),
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)

model_app = typer.Typer(help="The networks and weights files: list them, inspect one, calibrate a weights file, "
                             "compare candidates on validation sets.", no_args_is_help=True)
bench_app = typer.Typer(help="Speed benchmarks that print JSON.", no_args_is_help=True)
sim_app = typer.Typer(help="The forest-trail simulator: previews, datasets, benchmarks, a PX4 stand-in.",
                      no_args_is_help=True)
data_app = typer.Typer(help="Training data: import your own videos, inspect a folder, preview augmentation.",
                       no_args_is_help=True)
experiment_app = typer.Typer(help="The paper's experiments (test worlds by default): heldout (autonomy over several "
                                  "zigzags), latency (autonomy against TrailNet's latency), long (the 1 km flight), "
                                  "disturbance (Fig. 7), table1 (Table I), corners (one corner from several "
                                  "starts), objects and obstacles (the two stops), and sweep (worlds x models x "
                                  "settings, locally or on Ray).", no_args_is_help=True)
log_app = typer.Typer(help="Flight logs (MCAP): what one holds, and rescuing one whose writer was killed.",
                      no_args_is_help=True)

app.add_typer(model_app, name="model")
app.add_typer(bench_app, name="bench")
app.add_typer(sim_app, name="sim")
app.add_typer(data_app, name="data")
app.add_typer(experiment_app, name="experiment")
app.add_typer(log_app, name="log")

# the experiments' options for flying several flights at once (flight.fleet)
FLIGHT_WORKERS = typer.Option(1, "--workers", help="Local processes flying at once.")
FLIGHT_RAY = typer.Option(None, "--ray", help="Fly on Ray, a task per flight: local, auto or a cluster address "
                                              "(docs/scale.md).")
