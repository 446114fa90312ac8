"""`trailnav experiment latency`: autonomy against TrailNet's compute latency on held-out zigzags.

The same network flies the same test worlds once per latency (``flight.compute``: each estimate reaches the pilot
that long after its frame was taken, and the network works on one frame at a time), so the table says how fast a
drone's computer must run TrailNet for the closed loop to hold: 0 ms is the ideal, 11 ms a TX1-class TrailNet,
80-150 ms a small CPU running the two-pass shipped network. ``measured`` flies with this machine's own measured
compute times.

Each flight is a run folder OUT/latency-<L>/seed-N (summary.json, topdown.png; no video); a rerun flies only the
flights that are missing or were flown under other settings, revisions or weights.
"""

from __future__ import annotations

import contextlib
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from .. import splits
from ..errors import BadInputError
from ..runs import csv_text, read_json, start_run, write_bytes_atomic, write_json
from .compute import LatencyConfig
from .simflight import HELD_OUT_SEED_BASE, FlightConfig, SimFlight, flown_under_current_revisions, latency_rule

DEFAULT_LATENCIES_MS = (0.0, 11.0, 30.0, 80.0, 150.0)
MEASURED = "measured"


@dataclass
class LatencyExperimentConfig:
    latencies: tuple = DEFAULT_LATENCIES_MS  # ms, or "measured"
    flights: int = 3  # test worlds per latency
    first_seed: int = HELD_OUT_SEED_BASE + 1
    distance_m: float = 250.0
    trail: str = "zigzag"
    backend: str = "openvino-bf16"
    model: str | None = None
    threads: int | None = None

    def validate(self) -> "LatencyExperimentConfig":
        if not self.latencies:
            raise BadInputError("--latency: give at least one latency (ms, or 'measured')")
        for v in self.latencies:
            if v != MEASURED:
                LatencyConfig(trailnet_ms=float(v)).validate()
        if self.flights < 1:
            raise BadInputError(f"--flights must be >= 1, got {self.flights}")
        splits.require_split(self.seeds(), ("test", "val"), "the latency experiment's worlds")
        self.flight_config(self.seeds()[0], self.latencies[0]).validate()
        return self

    def seeds(self) -> list[int]:
        return [self.first_seed + i for i in range(self.flights)]

    def flight_config(self, seed: int, latency) -> FlightConfig:
        ms = None if latency == MEASURED else float(latency)
        return FlightConfig(seed=seed, trail=self.trail, distance_m=self.distance_m, backend=self.backend,
                            model=self.model, threads=self.threads, latency=LatencyConfig(trailnet_ms=ms),
                            video=False, mcap=False)


def parse_latencies(values: list[str]) -> tuple:
    out = []
    for v in values:
        if v.strip().lower() == MEASURED:
            out.append(MEASURED)
            continue
        try:
            out.append(float(v))
        except ValueError:
            raise BadInputError(f"--latency {v!r}: a number of milliseconds or 'measured'") from None
    return tuple(out) or DEFAULT_LATENCIES_MS


def _label(latency) -> str:
    return MEASURED if latency == MEASURED else f"{float(latency):g}ms"


def _is_current(summary: dict, cfg: LatencyExperimentConfig, latency) -> bool:
    fc = cfg.flight_config(summary.get("seed", -1), latency)
    return (flown_under_current_revisions(summary) and bool(summary)
            and summary.get("latency", {}).get("trailnet") == latency_rule(fc)
            and summary.get("goal_m") == cfg.distance_m and summary.get("trail") == cfg.trail
            and summary.get("backend") == cfg.backend
            and (cfg.model is None or summary.get("model") == cfg.model))


def aggregate(summaries: list[dict]) -> dict:
    """One row of the table: completed / passed counts beside the autonomy, so a flight that did not finish its
    distance can never look like a good one."""
    auto = [s["autonomy_pct"] for s in summaries]
    return {"flights": len(summaries),
            "completed": sum(bool(s["completed"]) for s in summaries),
            "passed": sum(bool(s.get("passed")) for s in summaries),
            "mean_autonomy_pct": round(float(np.mean(auto)), 2),
            "min_autonomy_pct": round(float(np.min(auto)), 2),
            "overrides": int(sum(s["overrides"] for s in summaries)),
            "collisions": int(sum(s["collisions"] for s in summaries)),
            "mean_abs_lateral_m": round(float(np.mean([s["mean_abs_lateral_m"] for s in summaries])), 4),
            "estimates_per_s": round(float(np.mean([s["modules"]["trailnet"]["estimates_per_s"]
                                                    for s in summaries])), 2),
            "capture_to_delivery_p50_ms": round(float(np.mean(
                [s["modules"]["trailnet"]["capture_to_delivery_ms"]["p50"] for s in summaries])), 1)}


def run_latency(cfg: LatencyExperimentConfig, out: str | Path, progress_ctx: Callable | None = None) -> dict:
    cfg.validate()
    out = Path(out)
    fc0 = cfg.flight_config(cfg.seeds()[0], cfg.latencies[0])
    if fc0.model is None and fc0.backend not in ("oracle", "oracle-3class"):
        from ..deploy.weights import default_model_path

        cfg.model = str(default_model_path())
    start_run(out, "experiment-latency", {"experiment": asdict(cfg)}, seed=cfg.first_seed)
    rows = []
    for latency in cfg.latencies:
        summaries = []
        for seed in cfg.seeds():
            run_dir = out / f"latency-{_label(latency)}" / f"seed-{seed}"
            try:
                s = read_json(run_dir / "summary.json", {})
            except BadInputError:  # torn by a power cut: flown again
                s = {}
            if not _is_current(s, cfg, latency):
                label = f"{_label(latency)} test #{splits.index_in_split(seed)}"
                ctx = progress_ctx(label, cfg.distance_m) if progress_ctx else contextlib.nullcontext(None)
                with ctx as cb:
                    s = SimFlight(cfg.flight_config(seed, latency), run_dir, progress=cb).run()
            summaries.append(s)
        rows.append({"latency": _label(latency), "latency_ms": None if latency == MEASURED else float(latency),
                     **aggregate(summaries), "seeds": cfg.seeds()})
        write_json(out / "latency.json", {"experiment": "latency", "config": asdict(cfg), "rows": rows})
    table = {"experiment": "latency", "config": asdict(cfg), "split": "test", "rows": rows}
    write_json(out / "latency.json", table)
    write_bytes_atomic(out / "latency.csv", csv_text(rows, COLUMNS).encode())
    write_bytes_atomic(out / "latency.md", markdown(table).encode())
    plot_latency(out / "latency.png", table)
    return table


COLUMNS = ("latency", "flights", "completed", "passed", "mean_autonomy_pct", "min_autonomy_pct", "overrides",
           "collisions", "mean_abs_lateral_m", "estimates_per_s", "capture_to_delivery_p50_ms")


def markdown(table: dict) -> str:
    c = table["config"]
    lines = [f"# Autonomy against TrailNet latency ({c['flights']} test-world {c['trail']}s of {c['distance_m']:g} m, "
             f"{c['backend']})", "",
             "| latency | completed | passed | autonomy mean (min) | overrides | collisions | mean abs lateral | "
             "estimates/s | capture to delivery p50 |", "|---|---|---|---|---|---|---|---|---|"]
    for r in table["rows"]:
        lines.append(f"| {r['latency']} | {r['completed']}/{r['flights']} | {r['passed']}/{r['flights']} | "
                     f"{r['mean_autonomy_pct']} % ({r['min_autonomy_pct']} %) | {r['overrides']} | {r['collisions']} | "
                     f"{r['mean_abs_lateral_m']} m | {r['estimates_per_s']} | {r['capture_to_delivery_p50_ms']} ms |")
    return "\n".join(lines) + "\n"


def plot_latency(path: Path, table: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [r for r in table["rows"] if r["latency_ms"] is not None]
    fig, ax = plt.subplots(figsize=(6.4, 3.6), dpi=120)
    if rows:
        x = [r["latency_ms"] for r in rows]
        ax.plot(x, [r["mean_autonomy_pct"] for r in rows], "o-", label="mean autonomy")
        ax.plot(x, [r["min_autonomy_pct"] for r in rows], "s--", label="worst flight")
        ax.plot(x, [100.0 * r["passed"] / r["flights"] for r in rows], "^:", label="flights passed (%)")
    for r in table["rows"]:
        if r["latency_ms"] is None:
            ax.axhline(r["mean_autonomy_pct"], color="grey", lw=0.8,
                       label=f"measured on this CPU ({r['capture_to_delivery_p50_ms']:g} ms p50)")
    ax.set_xlabel("TrailNet latency (ms, capture to delivery of its compute)")
    ax.set_ylabel("%")
    ax.set_ylim(-2, 102)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower left")
    c = table["config"]
    ax.set_title(f"{c['flights']} test {c['trail']}s, {c['distance_m']:g} m", fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
