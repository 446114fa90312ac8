"""The paper's Table I on this machine: for each network, parameters, run time per frame (per backend),
accuracy on held-out synthetic trails, and autonomy on held-out 250 m zigzags.

Steps (each cached in the output folder, so a killed run continues where it stopped; a rerun must keep the settings
that made the cached numbers, ``settings``):
1. data: synthetic IDSIA-rig (orientation) and lateral-rig datasets from the simulator, plus held-out ones from
   seeds never used for training (or folders you give);
2. training: stage ``vo`` and, for 6-output networks, stage ``lo`` (the paper's two-stage transfer learning),
   each bounded by ``budget_steps`` optimiser steps (``--budget``: tiny on a laptop, large on a GPU);
   networks you pass with ``--net ARCH=WEIGHTS`` are not trained;
3. run time: every inference backend on this machine (``trailnav.deploy.bench``; weights do not matter);
4. accuracy: ``trailnav.learn.evaluate`` on the held-out data, per head;
5. autonomy: closed-loop flights per network on the same held-out zigzags (``flights`` seeds, the first
   ``flight_seed``), with the virtual safety pilot; the row keeps every flight and their mean. One seed cannot
   separate networks (every network of a first run flew the first held-out zigzag at 100 %), hence several.
"""

from __future__ import annotations

import dataclasses
import json
import math
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from ..errors import BadInputError
from ..runs import read_json, start_run, write_bytes_atomic, write_json
from ..splits import world_seed
from .experiments import (HELDOUT_FLIGHTS_K, TABLE1_DATA_SEED, flight_at_100pct, flight_counts, flight_passed,
                          reusable, seed_name)
from .simflight import REVISIONS, FlightConfig, SimFlight

TABLE_I_ARCHS = ("giusti", "resnet18", "mini-alexnet", "squeezenet", "trailnet")
SKIPPABLE = ("runtime", "accuracy", "autonomy")


@dataclass
class Table1Config:
    archs: tuple = TABLE_I_ARCHS
    budget_steps: int = 60  # optimiser steps per training stage (the paper trained for hours on a GPU)
    batch_size: int = 16
    train_data: tuple = ()  # (idsia-rig dir, lateral-rig dir); generated when empty
    heldout_data: tuple = ()  # held-out folders; generated when empty
    train_trails: int = 4
    heldout_trails: int = 2
    frames_per_trail: int = 60
    data_seed: int = 11
    heldout_seed: int = TABLE1_DATA_SEED  # the held-out datasets' seed; their worlds are test worlds
    nets: dict = field(default_factory=dict)  # arch -> weights to use instead of training
    lr: dict = field(default_factory=dict)  # arch -> learning rate (default: trailnav train's)
    backends: tuple = ("torch-fp32", "torch-bf16", "onnxruntime-fp32", "openvino-bf16", "openvino-int8")
    runtime_iters: int = 30
    flight_seed: int = world_seed("test", HELDOUT_FLIGHTS_K)  # the first of ``flights`` consecutive test worlds
    flights: int = 3
    flight_distance_m: float = 250.0
    flight_backend: str = "openvino-bf16"
    threads: int | None = None
    skip: tuple = ()  # any of "runtime", "accuracy", "autonomy"

    def validate(self) -> "Table1Config":
        """Every setting checked before any data is generated or a network trained (one-line errors)."""
        from .. import nets
        from ..deploy.weights import read_header

        unknown = [a for a in self.archs if a not in nets.ARCHS]
        if unknown:
            raise BadInputError(f"unknown network(s) {', '.join(unknown)}; choose from {', '.join(nets.ARCHS)}")
        stray = sorted(set(self.nets) - set(self.archs)) + sorted(set(self.lr) - set(self.archs))
        if stray:
            raise BadInputError(f"--net/--lr name {', '.join(stray)}, which is not among the networks of this "
                                f"table ({', '.join(self.archs)})")
        for path in self.nets.values():  # a bad --net file is one line before hours of training the others
            read_header(path)
        bad_skip = [s for s in self.skip if s not in SKIPPABLE]
        if bad_skip:
            raise BadInputError(f"--skip {', '.join(bad_skip)}: choose from {', '.join(SKIPPABLE)}")
        least_flights = 0 if "autonomy" in self.skip else 1  # not after hours of training (flight_seeds)
        for name, value, least in (("--budget", self.budget_steps, 1), ("--flights", self.flights, least_flights),
                                   ("--trails", self.train_trails, 1), ("--frames", self.frames_per_trail, 1),
                                   ("batch size", self.batch_size, 1)):
            if int(value) < least:
                raise BadInputError(f"{name} must be at least {least}, got {value}")
        if not self.flight_distance_m > 0:
            raise BadInputError(f"--distance must be > 0 m, got {self.flight_distance_m}")
        from ..deploy.backends import BACKENDS

        bad_backends = [b for b in (*self.backends, self.flight_backend) if b not in BACKENDS]
        if bad_backends:
            raise BadInputError(f"--backend {', '.join(bad_backends)}: choose from {', '.join(BACKENDS)}")
        bad_lr = [f"{a}={v}" for a, v in self.lr.items() if not (math.isfinite(v) and v > 0)]
        if bad_lr:
            raise BadInputError(f"--lr {', '.join(bad_lr)}: a learning rate must be a finite number > 0")
        missing = [d for d in (*self.train_data, *self.heldout_data) if not Path(d).is_dir()]
        if missing:
            raise BadInputError(f"--data/--heldout {', '.join(missing)}: no such folder")
        return self


def _log(progress, text: str) -> None:
    if progress is not None:
        progress(text)


def make_datasets(cfg: Table1Config, out: Path, progress=None, *, train: bool = True, lateral: bool = True,
                  heldout: bool = True) -> tuple[list[str], list[str]]:
    """Training and held-out datasets (IDSIA rig for orientation, lateral rig for offset), each generated only
    where it is asked for and no folder was given: ``train`` (``lateral``: with the lateral-rig set, which only
    6-output networks train on) from train worlds, ``heldout`` from test worlds (``trailnav.splits``)."""
    from ..sim.dataset import DatasetConfig, write_dataset

    def gen(name, rig, trails, seed, split):
        d = out / "data" / name
        _log(progress, f"dataset {name}: {trails} trails x {cfg.frames_per_trail} poses ({rig} rig)")
        write_dataset(d, DatasetConfig(rig=rig, trails=trails, seed=seed, frames_per_trail=cfg.frames_per_trail,
                                       split=split), progress=False)
        return str(d)

    train_dirs = list(cfg.train_data) if cfg.train_data or not train else [
        gen("train-idsia", "idsia", cfg.train_trails, cfg.data_seed, "train"),
        *([gen("train-lateral", "lateral", cfg.train_trails, cfg.data_seed + 1, "train")] if lateral else [])]
    held = list(cfg.heldout_data) if cfg.heldout_data or not heldout else [
        gen("heldout-idsia", "idsia", cfg.heldout_trails, cfg.heldout_seed, "test"),
        gen("heldout-lateral", "lateral", cfg.heldout_trails, cfg.heldout_seed + 1, "test")]
    return train_dirs, held


def _split_by_rig(dirs: list[str]) -> tuple[list[str], list[str]]:
    vo = [d for d in dirs if "lateral" not in Path(d).name]
    lo = [d for d in dirs if "lateral" in Path(d).name] or vo
    return vo or dirs, lo


def train_arch(arch: str, cfg: Table1Config, train_dirs: list[str], out: Path, progress=None) -> tuple[str, float]:
    """Two-stage training bounded by the budget; returns (weights path, training seconds)."""
    import time

    from .. import nets
    from ..learn.train import TrainConfig, train

    final = out / "models" / f"{arch}.safetensors"
    # stamped before training: a rerun under other settings must not pick up these (or half-trained) weights
    stamp, mine = out / "train" / f"{arch}.json", json.loads(json.dumps(settings(cfg, arch)["weights"]))
    if stamp.is_file():
        _refuse_other(out, arch, "weights", json.loads(stamp.read_text()), mine)
    else:
        stamp.parent.mkdir(parents=True, exist_ok=True)
        write_json(stamp, mine)
    if final.is_file():
        meta = read_json(out / "models" / f"{arch}.json", {})
        return str(final), float(meta.get("train_s", 0.0))
    final.parent.mkdir(parents=True, exist_ok=True)
    vo_dirs, lo_dirs = _split_by_rig(train_dirs)
    outputs = nets.arch_info(arch)["outputs"]
    t0 = time.time()
    lr = {"lr": float(cfg.lr[arch])} if arch in cfg.lr else {}
    common = dict(arch=arch, max_steps=cfg.budget_steps, **lr, epochs=1000, batch_size=cfg.batch_size,
                  checkpoint_every_steps=max(10, cfg.budget_steps), warmup_steps=min(20, cfg.budget_steps // 4),
                  workers=1, threads=cfg.threads)
    _log(progress, f"train {arch}: stage vo, {cfg.budget_steps} steps")
    vo_run = out / "train" / f"{arch}-vo"
    if not _trained(vo_run, cfg.budget_steps):
        train(TrainConfig(stage="vo", data=tuple(vo_dirs), out=str(vo_run), resume=_resumable(vo_run), **common),
              progress=False)
    weights = vo_run / "model.safetensors"
    if outputs == 6:
        _log(progress, f"train {arch}: stage lo, {cfg.budget_steps} steps")
        lo_run = out / "train" / f"{arch}-lo"
        if not _trained(lo_run, cfg.budget_steps):
            train(TrainConfig(stage="lo", data=tuple(lo_dirs), out=str(lo_run), init=str(weights),
                              resume=_resumable(lo_run), **common), progress=False)
        weights = lo_run / "model.safetensors"
    train_s = time.time() - t0
    write_bytes_atomic(final, weights.read_bytes())  # a kill mid-copy must not leave weights a rerun takes
    write_json(out / "models" / f"{arch}.json", {"train_s": round(train_s, 1), "budget_steps": cfg.budget_steps,
                                                  "from": str(weights), **lr})
    return str(final), train_s


def _trained(run: Path, steps: int) -> bool:
    """Whether a training stage finished its budget: its weights are written at every epoch's end, so only the
    summary of a run that was not stopped and reached ``steps`` says it is done (not the file's existence)."""
    try:
        summary = json.loads((run / "summary.json").read_text())
    except (OSError, ValueError):
        return False
    return isinstance(summary, dict) and "stopped" not in summary and int(summary.get("global_step", 0)) >= steps \
        and (run / "model.safetensors").is_file()


def _resumable(run: Path) -> bool:
    """A killed stage continues from its checkpoint (``train --resume``) instead of being refused (a broken
    last.ckpt then says which intact one to link)."""
    from ..learn.train import run_started

    return run_started(run)


def runtime_ms(arch: str, cfg: Table1Config) -> dict:
    """Median ms per frame (preprocessing included) of each backend for this architecture."""
    from .. import nets
    from ..deploy.bench import bench_infer
    from ..deploy.weights import save_weights

    with tempfile.TemporaryDirectory() as tmp:
        p = Path(tmp) / f"{arch}.safetensors"
        save_weights(p, nets.build(arch, seed=0), arch, provenance={"source": "random init (timing only)"})
        res = bench_infer(list(cfg.backends), p, iters=cfg.runtime_iters, rounds=2, threads=cfg.threads or 2)
    return {name: r.get("median_ms") for name, r in res.get("backends", {}).items()}


def accuracy(weights: str, heldout: list[str]) -> dict:
    from ..deploy.weights import load_for_inference
    from ..learn.evaluate import evaluate_model

    model, _ = load_for_inference(weights)
    r = evaluate_model(model, heldout, workers=1)
    return {h: {"accuracy": round(r[h]["accuracy"], 4), "mean_max_prob": round(r[h]["mean_max_prob"], 4),
                "n": r[h]["n"]} for h in ("vo", "lo") if h in r}


FLIGHT_KEYS = ("autonomy_pct", "overrides", "distance_m", "mean_abs_lateral_m", "collisions", "completed",
               "end_reason", "realtime_factor")  # kept per flight, with "passed" (experiments.flight_passed)


def autonomy_job(weights: str, cfg: Table1Config, seed: int, index: int = 0):
    """One closed-loop flight of these weights on the held-out zigzag of world ``seed``, as a ``fleet`` job."""
    from .. import config as config_io
    from .fleet import FlightJob

    fc = FlightConfig(seed=seed, trail="zigzag", distance_m=cfg.flight_distance_m, backend=cfg.flight_backend,
                      model=str(Path(weights).resolve()), threads=cfg.threads, video=False, mcap=False)
    return FlightJob(f"{Path(weights).stem} {seed_name(seed)}", None, config_io.to_dict(fc), index)


def autonomy_flight(job, progress=None) -> dict:
    """A table1 flight (``fleet``): what the table keeps of it (no run folder)."""
    from .fleet import flight_config

    s = SimFlight(flight_config(job), None, progress=progress).run()
    return {**{k: s[k] for k in FLIGHT_KEYS}, "passed": flight_passed(s), **REVISIONS}


def flight_seeds(cfg: Table1Config) -> list[int]:
    if cfg.flights < 1:
        raise BadInputError("table1 needs at least one autonomy flight per network (--flights)")
    return [cfg.flight_seed + i for i in range(cfg.flights)]


def aggregate_flights(flights: dict) -> dict:
    """Per-seed flight summaries -> the table's autonomy cells: mean autonomy, the worst flight, overrides and
    collisions summed, how many flights completed their distance and how many passed at 100 % (completed, no
    collision, 100 % autonomy: ``experiments.flight_at_100pct``), and how many flights."""
    if not flights:
        raise BadInputError("no autonomy flights to aggregate")
    rows = list(flights.values())
    pct = [r["autonomy_pct"] for r in rows]
    counts = flight_counts(rows)
    return {"autonomy_pct": round(sum(pct) / len(pct), 2), "min_autonomy_pct": min(pct), "n": len(rows),
            "overrides": sum(r["overrides"] for r in rows), "collisions": counts["collisions"],
            "completed": counts["completed"], "flights_at_100pct": counts["flights_at_100pct"],
            "mean_abs_lateral_m": round(sum(r["mean_abs_lateral_m"] for r in rows) / len(rows), 4),
            "seeds": [int(k) for k in flights], "failed_seeds": [int(k) for k, r in flights.items()
                                                                 if not flight_at_100pct(r)]}


def _fly_all(row: dict, cfg: Table1Config, progress, progress_ctx, save, workers: int = 1,
             ray: str | None = None) -> None:
    """Fly every seed not yet in row["flights"], saving after each (``workers`` local processes or Ray fly
    several at once: ``fleet.run_flights``). A flight judged by an older safety pilot (``SAFETY_REVISION``),
    flown in an older world (``WORLD_REVISION``; none recorded = 1) or recorded without what the aggregate reads
    (``experiments.reusable``: whether it completed, its collisions, whether it passed) is flown again."""
    from .fleet import run_flights

    flights = row.setdefault("flights", {})
    todo = [seed for seed in flight_seeds(cfg) if not reusable(flights.get(str(seed), {}), also=("passed",))]
    if todo:
        _log(progress, f"autonomy flights {row['arch']}: {', '.join(seed_name(s) for s in todo)}")
        jobs = [autonomy_job(row["weights"], cfg, seed, k) for k, seed in enumerate(todo)]

        def keep(job, result) -> None:
            flights[str(todo[job.index])] = result
            save()

        run_flights(autonomy_flight, jobs, workers=workers, ray=ray, progress_ctx=progress_ctx, on_done=keep)
    chosen = {str(s): flights[str(s)] for s in flight_seeds(cfg)}
    row["flight"] = aggregate_flights(chosen)


def settings(cfg: Table1Config, arch: str) -> dict:
    """What made each cached part of ``arch``'s row, by the option that sets it: its weights, its held-out
    accuracy (and the weights), its flights (and the weights). Run time depends on neither."""
    gen_train, gen_held = not cfg.train_data, not cfg.heldout_data
    if arch in cfg.nets:
        weights = {"--net": str(cfg.nets[arch])}
    else:
        weights = {"--net": None, "--budget": cfg.budget_steps, "batch size": cfg.batch_size,
                   "--lr": cfg.lr.get(arch), "--data": list(cfg.train_data) or None,
                   "--trails": cfg.train_trails if gen_train else None,
                   "--frames": cfg.frames_per_trail if gen_train else None,
                   "data seed": cfg.data_seed if gen_train else None}
    held = {"--heldout": list(cfg.heldout_data) or None, "held-out trails": cfg.heldout_trails if gen_held else None,
            "--frames": cfg.frames_per_trail if gen_held else None,
            "held-out seed": cfg.heldout_seed if gen_held else None,
            "held-out worlds": "test" if gen_held else None}
    return {"weights": weights, "accuracy": held,
            "flights": {"--distance": cfg.flight_distance_m, "flight backend": cfg.flight_backend}}


def _legacy_settings(arch: str, row: dict, old: dict) -> dict:
    """A row written before rows kept their settings: its table's config, with what the row itself recorded."""
    names = {f.name for f in dataclasses.fields(Table1Config)}
    c = Table1Config(**{k: v for k, v in old.items() if k in names})
    if "weights" in row and row.get("train_s") is None:
        c.nets = {arch: row["weights"]}
    else:
        c.nets, c.lr = {}, ({arch: row["lr"]} if "lr" in row else {})
        c.budget_steps = row.get("budget_steps", c.budget_steps)
    return settings(c, arch)


_PARTS = {"weights": "weights were made", "accuracy": "held-out accuracy was measured", "flights": "flights were flown"}


def _refuse_other(out, arch: str, part: str, old: dict, new: dict, keys=None, weights=None) -> None:
    def show(v):
        return "unset" if v is None else f"{v:g}" if isinstance(v, float) else v

    # measuring the same weights anew needs no retraining: say how to take them along
    reuse = f" (with --net {arch}={weights})" if part != "weights" and weights else ""
    for k in keys if keys is not None else {**old, **new}:
        if old.get(k) != new.get(k):
            raise BadInputError(f"{out}: {arch}'s {_PARTS[part]} with {k} {show(old.get(k))}, not "
                                f"{show(new.get(k))}; a rerun continues only under the same settings: use another "
                                f"--out{reuse}, or delete {out} to start afresh")


def _check_rerun(rows: dict, old_cfg: dict, cfg: Table1Config, out: Path) -> None:
    """Every cached part of every row must have been made under this run's settings (one line naming the first that
    differs), so that table1.json's config describes all of it. A network not in this run keeps its own --net
    and --lr (they may not be given for it), but not the shared settings."""
    for arch, row in rows.items():
        row["settings"] = row.get("settings") or _legacy_settings(arch, row, old_cfg)
        new = json.loads(json.dumps(settings(cfg, arch)))  # as read back from JSON: lists, not tuples
        for part, done in (("weights", "weights" in row), ("accuracy", "accuracy" in row),
                           ("flights", bool(row.get("flights")))):
            old = row["settings"].get(part, {})
            keys = None if arch in cfg.archs else [k for k in old if k in new[part] and k not in ("--net", "--lr")]
            if done:
                _refuse_other(out, arch, part, old, new[part], keys, row.get("weights"))


def run_table1(cfg: Table1Config, out: str | Path, progress: Callable[[str], None] | None = None,
               progress_ctx=None, *, workers: int = 1, ray: str | None = None) -> dict:
    """The table (see the module); ``workers`` / ``ray``: how its autonomy flights fly (``fleet.run_flights``)."""
    from .. import nets

    from .fleet import check_workers

    out = Path(out)
    cfg.validate()
    check_workers(workers, ray)
    table_path = out / "table1.json"
    old = read_json(table_path, {})
    rows: dict = old.get("rows", {})
    _check_rerun(rows, old.get("config", {}), cfg, out)  # before run.json is rewritten or any work
    start_run(out, "experiment-table1", {"experiment": dataclasses.asdict(cfg)}, seed=cfg.data_seed)

    def save():  # after each step and flight: a kill or a later failure loses at most the step in progress
        write_json(table_path, {"experiment": "table1", "config": dataclasses.asdict(cfg), "rows": rows})

    to_train = [a for a in cfg.archs if a not in cfg.nets and "weights" not in rows.get(a, {})]
    train_dirs, held = make_datasets(cfg, out, progress, train=bool(to_train),
                                     lateral=any(nets.arch_info(a)["outputs"] == 6 for a in to_train),
                                     heldout="accuracy" not in cfg.skip)
    for arch in cfg.archs:
        row = rows.setdefault(arch, {})
        info = nets.arch_info(arch)
        row.update({"arch": arch, "outputs": info["outputs"], "params": info["params"],
                    "paper": nets.PAPER_TABLE_I.get(arch, {})})
        row["settings"] = settings(cfg, arch)  # _check_rerun: any part already here was made under these
        if "weights" not in row:
            if arch in cfg.nets:
                row["weights"], row["train_s"] = str(cfg.nets[arch]), None
            else:
                row["weights"], row["train_s"] = train_arch(arch, cfg, train_dirs, out, progress)
                row["train_s"] = round(row["train_s"], 1)
                row["budget_steps"] = cfg.budget_steps
                if arch in cfg.lr:
                    row["lr"] = cfg.lr[arch]
            save()
        # timings depend on the backends, iterations and threads only: a backend not yet timed is timed now
        if "runtime" not in cfg.skip and any(b not in row.get("runtime_ms", {}) for b in cfg.backends):
            _log(progress, f"run time {arch}")
            row["runtime_ms"] = {**row.get("runtime_ms", {}), **runtime_ms(arch, cfg)}
            save()
        if "accuracy" not in cfg.skip and "accuracy" not in row:
            _log(progress, f"held-out accuracy {arch}")
            row["accuracy"] = accuracy(row["weights"], held)
            save()
        if "autonomy" not in cfg.skip:
            _fly_all(row, cfg, progress, progress_ctx, save, workers, ray)
        save()
    (out / "table1.md").write_text(markdown(rows, cfg))
    return {"experiment": "table1", "config": dataclasses.asdict(cfg), "rows": rows}


def _train_cell(seconds: float, steps) -> str:
    took = "< 0.1 s" if seconds < 0.1 else f"{seconds:.1f} s" if seconds < 10 else f"{seconds:.0f} s"
    return f"{took} ({steps} step{'' if steps == 1 else 's'})"


def markdown(rows: dict, cfg: Table1Config) -> str:
    head = ("| network | classes | params | train | " + " | ".join(f"{b} ms" for b in cfg.backends)
            + f" | held-out acc (vo / lo) | autonomy ({cfg.flight_distance_m:g} m zigzags) "
              f"| at 100 % (completed, no collision) | completed | collisions "
              f"| paper: params, runtime, acc, autonomy |")
    sep = "|" + "---|" * (10 + len(cfg.backends))
    lines = [head, sep]
    paper_acc = {"giusti": ("79 %", "80 %"), "resnet18": ("92 %", "88 %"), "mini-alexnet": ("81 %", "97 %"),
                 "squeezenet": ("86 %", "98 %"), "trailnet": ("84 %", "100 %")}
    for arch, r in rows.items():
        rt = r.get("runtime_ms", {})
        acc = r.get("accuracy", {})
        fl = r.get("flight", {})
        accs = " / ".join(f"{100 * acc[h]['accuracy']:.0f} %" for h in ("vo", "lo") if h in acc) or "-"
        auto = "-" if "autonomy_pct" not in fl else f"{fl['autonomy_pct']} %"
        if fl.get("n"):
            auto += (f" ({fl['n']} flight{'' if fl['n'] == 1 else 's'}, min {fl['min_autonomy_pct']} %, "
                     f"{fl['overrides']} overrides)")
        n = fl.get("n")
        passes = "-" if not n or "flights_at_100pct" not in fl else f"{fl['flights_at_100pct']}/{n}"
        done = "-" if not n or "completed" not in fl else f"{fl['completed']}/{n}"
        hits = "-" if not n else str(fl.get("collisions", "-"))
        train = "given" if r.get("train_s") is None else _train_cell(r["train_s"], r.get("budget_steps"))
        p = r.get("paper", {})
        pa = paper_acc.get(arch, ("-", "-"))
        lines.append(f"| {arch} | {r['outputs']} | {r['params'] / 1e6:.2f}M | {train} | "
                     + " | ".join("-" if rt.get(b) is None else f"{rt[b]:.1f}" for b in cfg.backends)
                     + f" | {accs} | {auto} | {passes} | {done} | {hits} | {p.get('params', '-')}, "
                       f"{p.get('runtime', '-')}, {pa[0]}, {pa[1]} |")
    return "\n".join(lines) + "\n"
