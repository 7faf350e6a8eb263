"""The training-recipe study of the demo network (issue #22, ``docs/training_study.md``).

Short runs of one budget with the project's own ``train``, each changing one factor of the shipped
recipe (train preset ``demo_network``): per-bit loss weights, learning-rate schedule, points per
crop, crop size, training images, one head for all objects; plus the shipped recipe with a second
seed, for the run-to-run spread. Every run is resumable: a run whose folder holds the same config
continues from its newest checkpoint, a finished one is not redone, and a changed config starts
afresh.

Selection reads the *validation* images only (the training images each run held out, never the
test split): the mean held-out bit accuracy of bits 0-5, 6-9 and 10-15 on the visible object
points of those images (the network's own predicted points, as the solver sees them), and A2
ADD(-S) (HiPose pruning, no ICP) there, with GT-oracle boxes and the seeded 10 % jitter of
``make demo``. Each run's evaluation is cached in its folder, keyed on the SHA-256 of its
``model_final.pt`` and on the evaluation settings.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import re
import shutil
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hipose_bop.atomic import atomic_write
from hipose_bop.file_io import file_sha256

__all__ = [
    "StudySetting",
    "StudyConfig",
    "STUDY_SETTINGS",
    "BIT_GROUPS",
    "setting_train_config",
    "train_setting",
    "evaluate_setting",
    "evaluate_reference",
    "run_study",
    "prepare_study_datasets",
    "STUDY_DATASETS",
    "study_table_markdown",
    "step_wall_time_s",
]

# Mean held-out bit accuracy over these bits (issue #22's table).
BIT_GROUPS = {"bits 0-5": (0, 6), "bits 6-9": (6, 10), "bits 10-15": (10, 16)}
EVAL_VERSION = "training-study-eval-v1"


@dataclass(frozen=True)
class StudySetting:
    """One run of the study: ``overrides`` are ``--set`` assignments on the train preset;
    ``dataset`` the demo dataset it trains on (the data factor's larger one has its own name)."""

    factor: str
    setting: str
    overrides: tuple[str, ...] = ()
    dataset: str = "demo"

    @property
    def run_id(self) -> str:
        return re.sub(r"[^a-z0-9]+", "_", f"{self.factor} {self.setting}".lower()).strip("_")


SHIPPED = "shipped recipe"
REFERENCE = "reference"
# One factor changed at a time from the shipped recipe (bit_weight_decay 0.6 fixed, constant lr 5e-3,
# 1024 points, 128 px crops, 400 images, one 17-channel head block per object). The order is the order
# of the runs: the shipped recipe first (the reference), then the factors the issue suspects most.
STUDY_SETTINGS: tuple[StudySetting, ...] = (
    StudySetting(SHIPPED, "seed 0"),
    StudySetting("bit weights", "uniform", ("loss.bit_weight_decay=1.0",)),
    StudySetting("learning rate", "cosine, warm-up 100", ("optim.lr_schedule=cosine", "optim.warmup_steps=100",
                                                         "optim.lr_min_fraction=0.02")),
    StudySetting(SHIPPED, "seed 1", ("schedule.seed=1",)),
    StudySetting("bit weights", "anneal 0.6 to uniform", ("loss.bit_weight_schedule=anneal",)),
    StudySetting("bit weights", "curriculum (levels open over the first half)",
                 ("loss.bit_weight_schedule=curriculum", "loss.bit_schedule_fraction=0.5",
                  "loss.bit_weight_decay=1.0")),
    StudySetting("learning rate", "step decay x0.1 at 60 % and 85 %",
                 ("optim.lr_schedule=step", "optim.lr_step_milestones=[0.6, 0.85]", "optim.lr_step_gamma=0.1")),
    StudySetting("points per crop", "2048", ("dataset.n_points=2048",)),
    StudySetting("crop size", "160 px", ("dataset.crop_size=160",)),
    StudySetting("training images", "1200", (), dataset="demo1200"),
    StudySetting("heads", "one shared head", ("model.head=shared",)),
)


@dataclass
class StudyConfig:
    """Where and how long: ``steps`` per run (one budget for all), validation and checkpoint
    interval, the train preset every setting starts from, and the settings to run (default all)."""

    datasets_root: Path
    work_dir: Path
    steps: int = 1500
    val_every: int = 250
    checkpoint_every: int = 250
    train_preset: str = "demo_network"
    settings: tuple[StudySetting, ...] = STUDY_SETTINGS
    device: str = "cpu"
    eval_seed: int = 0
    n_boot: int = 1000
    extra_overrides: tuple[str, ...] = field(default_factory=tuple)
    # The shipped network, evaluated on the same validation images as the reference row (None: none).
    reference_checkpoint: Path | None = None

    def run_dir(self, setting: StudySetting) -> Path:
        return self.work_dir / "runs" / setting.run_id


def setting_train_config(study: StudyConfig, setting: StudySetting) -> Any:
    """The TrainConfig of one setting: the preset, the setting's overrides, the study's budget."""
    from hipose_bop.train.config import load_config

    overrides = [
        f"dataset.root={study.datasets_root}", f"dataset.name={setting.dataset}",
        f"schedule.iterations={study.steps}", f"schedule.val_every={study.val_every}",
        f"schedule.checkpoint_every={study.checkpoint_every}", "schedule.keep_last=2",
        f"logging.out_dir={study.work_dir / 'runs'}", f"logging.run_name={setting.run_id}",
        "logging.tensorboard=false", "logging.progress=false", f"device={study.device}",
        *setting.overrides, *study.extra_overrides,
    ]
    return load_config(study.train_preset, overrides)


def train_setting(study: StudyConfig, setting: StudySetting) -> Path:
    """Train one setting to the budget (resuming; a folder of another config starts afresh);
    returns its run folder."""
    from hipose_bop.train.loop import train

    config = setting_train_config(study, setting)
    run_dir = study.run_dir(setting)
    stamp = run_dir / "study_config.json"
    wanted = _config_stamp(config)
    if not (stamp.is_file() and stamp.read_text() == wanted):
        if run_dir.exists():
            shutil.rmtree(run_dir)  # checkpoints of another config must not be resumed
        run_dir.mkdir(parents=True)
        with atomic_write(stamp) as handle:
            handle.write(wanted)
    if not (run_dir / "model_final.pt").is_file():
        train(config, resume=True)
    return run_dir


def step_wall_time_s(train_rows: Sequence[dict[str, float]], batch_size: int) -> float:
    """Wall time of the optimisation steps, from ``train.csv``'s throughput: the steps times the
    median time per step of the logged intervals. The median, so that an interval in which the job
    was paused or the machine briefly loaded does not count (a resumed run's rows are those of the
    steps that count, so no bookkeeping of interruptions is needed either)."""
    if not train_rows:
        return 0.0
    per_step_s = [batch_size / max(row["samples_per_s"], 1e-9) for row in train_rows]
    return float(train_rows[-1]["step"]) * float(np.median(per_step_s))


def evaluate_setting(study: StudyConfig, setting: StudySetting, run_dir: Path) -> dict[str, Any]:
    """Held-out bit accuracy per bit and A2 ADD(-S) (with its bootstrap interval) on the run's
    validation images, plus its curve, steps and step wall time; cached in ``study_eval.json``."""
    config = setting_train_config(study, setting)
    return _evaluate_cached(study, setting, config, run_dir / "model_final.pt", run_dir)


def evaluate_reference(study: StudyConfig, checkpoint: Path) -> dict[str, Any]:
    """The shipped network (its recipe trained to the full 8000 steps) on the validation images of
    the shipped recipe's study run (seed 0: the images the shipped run held out too): the bar a
    recipe must clear to be re-shipped. Steps and wall time come from its model card."""
    from hipose_bop.model.shipped import verify_shipped_checkpoint

    card = verify_shipped_checkpoint(checkpoint)
    setting = StudySetting(REFERENCE, f"shipped network ({card['steps']} steps)")
    out_dir = study.work_dir / "reference"
    out_dir.mkdir(parents=True, exist_ok=True)
    result = _evaluate_cached(study, setting, setting_train_config(study, study.settings[0]), checkpoint, out_dir)
    return {**result, "steps": int(card["steps"]), "step_wall_time_s": float(card["wall_time_s"]),
            "curve": card.get("learning_curve", {"train": [], "val": []})}


def _evaluate_cached(study: StudyConfig, setting: StudySetting, config: Any, checkpoint: Path,
                     out_dir: Path) -> dict[str, Any]:
    key = hashlib.sha256(json.dumps([EVAL_VERSION, file_sha256(checkpoint), study.eval_seed, study.n_boot,
                                     str(study.datasets_root), setting.dataset]).encode()).hexdigest()
    cache = out_dir / "study_eval.json"
    if cache.is_file():
        cached = json.loads(cache.read_text())
        if cached.get("key") == key:
            return dict(cached["result"])
    result = _measure(study, setting, config, checkpoint, out_dir)
    with atomic_write(cache) as handle:
        handle.write(json.dumps({"key": key, "result": result}, indent=1, allow_nan=False))
    return result


def _measure(study: StudyConfig, setting: StudySetting, config: Any, final: Path, run_dir: Path) -> dict[str, Any]:
    from hipose_bop.data import BopDataset
    from hipose_bop.pipeline.network_benchmark import predict_with_oracle_boxes
    from hipose_bop.pipeline.predict import load_networks
    from hipose_bop.solvers import error_stats
    from hipose_bop.solvers import study as solver_study
    from hipose_bop.solvers.compare import objects_from_dataset
    from hipose_bop.train.dataset import validation_image_keys
    from hipose_bop.train.export import read_learning_curve

    networks = load_networks(final, device=study.device)
    obj_ids = sorted(networks)
    dataset = BopDataset(study.datasets_root, setting.dataset)
    images = validation_image_keys(config.dataset, obj_ids, config.schedule.seed)
    predictions = predict_with_oracle_boxes(dataset, config.dataset.split, networks, images,
                                            run_dir / "study_val_predictions", seed=study.eval_seed,
                                            device=study.device)
    solver_objects, sim_objects = objects_from_dataset(dataset, obj_ids)
    stats = error_stats.measure_error_statistics(predictions, sim_objects)
    a2 = solver_study.run_solver_study(predictions, solver_objects, ["A2"], n_boot=study.n_boot,
                                       seed=study.eval_seed, progress=False).add_s["A2"]
    bits = [float(b) for b in stats.bit_accuracy]
    curve = read_learning_curve(run_dir)
    train_rows = curve["train"]
    return {
        "run_id": setting.run_id, "factor": setting.factor, "setting": setting.setting,
        "overrides": list(setting.overrides), "dataset": setting.dataset,
        "steps": int(train_rows[-1]["step"]) if train_rows else 0,
        "step_wall_time_s": step_wall_time_s(train_rows, config.schedule.batch_size),
        "validation_images": len(images), "validation_instances": len(predictions),
        "bit_accuracy_validation": bits,
        **{name: sum(bits[a:b]) / (b - a) for name, (a, b) in BIT_GROUPS.items()},
        "a2_add_s_pct": [a2.value, a2.lo, a2.hi],
        "curve": curve,
    }


# The data factor's larger training set: the shipped network's dataset preset with three times the
# training scenes (1200 images), same objects, test split and generator seed.
STUDY_DATASETS = {"demo": {}, "demo1200": {"n_train_scenes": 120, "name": "demo1200"}}


def prepare_study_datasets(study: StudyConfig, progress: bool = True) -> None:
    """Generate (when missing or changed), encode and label every dataset the settings train on."""
    from hipose_bop.pipeline.demo import prepare_demo_dataset
    from hipose_bop.synth.config import DemoConfig

    for name in sorted({s.dataset for s in study.settings}):
        config = DemoConfig.preset("demo_network", seed=0, **STUDY_DATASETS[name])
        prepare_demo_dataset(study.datasets_root, demo_config=config, progress=progress)


def run_study(study: StudyConfig, *, train_missing: bool = True, progress: bool = True) -> list[dict[str, Any]]:
    """Train (``train_missing``) and evaluate every setting in order; a setting not trained yet
    is reported as pending. Returns one row per setting."""
    from tqdm import tqdm

    from hipose_bop.train.export import read_learning_curve

    rows: list[dict[str, Any]] = []
    if study.reference_checkpoint is not None:
        rows.append({"status": "done", **evaluate_reference(study, study.reference_checkpoint)})
    for setting in tqdm(study.settings, desc="training study", disable=not progress):
        run_dir = study.run_dir(setting)
        if train_missing:
            train_setting(study, setting)
        if (run_dir / "model_final.pt").is_file() and _same_config(study, setting, run_dir):
            rows.append({"status": "done", **evaluate_setting(study, setting, run_dir)})
        else:
            done = read_learning_curve(run_dir)["train"]
            rows.append({"status": "pending", "run_id": setting.run_id, "factor": setting.factor,
                         "setting": setting.setting, "overrides": list(setting.overrides),
                         "dataset": setting.dataset, "steps": int(done[-1]["step"]) if done else 0})
    return rows


def _config_stamp(config: Any) -> str:
    """What a run folder records of its config, to tell its checkpoints apart from another config's."""
    return json.dumps(dataclasses.asdict(config), sort_keys=True, default=str, allow_nan=False)


def _same_config(study: StudyConfig, setting: StudySetting, run_dir: Path) -> bool:
    stamp = run_dir / "study_config.json"
    return stamp.is_file() and stamp.read_text() == _config_stamp(setting_train_config(study, setting))


def study_table_markdown(rows: Sequence[dict[str, Any]], budget_steps: int) -> str:
    """The study's one table: factor, setting, validation bits 0-5 / 6-9 / 10-15, validation A2
    ADD(-S) with its 95 % bootstrap interval, steps, wall time of the steps."""
    lines = ["| factor | setting | val bits 0-5 | val bits 6-9 | val bits 10-15 | val A2 ADD(-S) % [95 % CI] "
             "| steps | step wall time (min) |", "|---|---|---|---|---|---|---|---|"]
    for row in rows:
        if row["status"] != "done":
            lines.append(f"| {row['factor']} | {row['setting']} | pending | | | | "
                         f"{row['steps']}/{budget_steps} | |")
            continue
        a2, lo, hi = row["a2_add_s_pct"]
        lines.append(f"| {row['factor']} | {row['setting']} | {row['bits 0-5']:.3f} | {row['bits 6-9']:.3f} | "
                     f"{row['bits 10-15']:.3f} | {a2:.1f} [{lo:.1f}, {hi:.1f}] | {row['steps']} | "
                     f"{row['step_wall_time_s'] / 60:.0f} |")
    return "\n".join(lines) + "\n"


DOC_BEGIN = "<!-- training-study:begin (generated by benchmarks/bench_training_study.py; do not edit) -->"
DOC_END = "<!-- training-study:end -->"


def study_doc_block(report: dict[str, Any], curves_png: str | None) -> str:
    """The generated part of ``docs/training_study.md``: budget, machine, the table, the curves."""
    rows = report["rows"]
    done = [r for r in rows if r["status"] == "done"]
    lines = [DOC_BEGIN, "",
             f"Budget {report['steps']} steps of batch {report['batch_size']} per run, train preset "
             f"`{report['train_preset']}` with one factor changed; {len(done)} of {len(rows)} runs done. "
             f"Validation: {report['validation']}. Machine: {report['machine']}.", "",
             study_table_markdown(rows, report["steps"]).rstrip()]
    spread = report.get("seed_spread")
    if spread:
        lines += ["", f"Run-to-run spread (shipped recipe, seeds 0 and 1): bits 6-9 "
                      f"{spread['bits 6-9']:.3f}, A2 {spread['a2_pts']:.1f} points."]
    if curves_png:
        lines += ["", f"![validation curves]({curves_png})"]
    lines += ["", DOC_END]
    return "\n".join(lines) + "\n"


def seed_spread(rows: Sequence[dict[str, Any]]) -> dict[str, float] | None:
    """|seed 0 - seed 1| of the shipped recipe, per reported quantity (None until both ran)."""
    by_setting = {r["setting"]: r for r in rows if r["factor"] == SHIPPED and r["status"] == "done"}
    if not {"seed 0", "seed 1"} <= set(by_setting):
        return None
    a, b = by_setting["seed 0"], by_setting["seed 1"]
    out = {name: abs(a[name] - b[name]) for name in BIT_GROUPS}
    out["a2_pts"] = abs(a["a2_add_s_pct"][0] - b["a2_add_s_pct"][0])
    return out


def plot_study_curves(rows: Sequence[dict[str, Any]], path: Path) -> None:
    """Validation bit accuracy of bits 0-5 and 6-9 (from each run's val.csv) against the step."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharex=True)
    for row in rows:
        val = row.get("curve", {}).get("val", [])
        if not val or "bits6_9_acc" not in val[0]:
            continue
        steps = [v["step"] for v in val]
        label = f"{row['factor']}: {row['setting']}"
        axes[0].plot(steps, [v["bits0_5_acc"] for v in val], label=label)
        axes[1].plot(steps, [v["bits6_9_acc"] for v in val], label=label)
    for ax, title in zip(axes, ("validation bits 0-5 (training loop)", "validation bits 6-9 (training loop)")):
        ax.set_title(title)
        ax.set_xlabel("step")
        ax.axhline(0.5, color="grey", lw=0.5)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("bit accuracy (visible GT points)")
    axes[1].legend(fontsize=6, loc="upper left")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(path, "wb") as handle:
        fig.savefig(handle, format="png", dpi=110, metadata={"Software": None})
    plt.close(fig)


def replace_doc_block(doc_text: str, block: str) -> str:
    """``doc_text`` with its generated block replaced (appended when it has none)."""
    if DOC_BEGIN in doc_text and DOC_END in doc_text:
        head, rest = doc_text.split(DOC_BEGIN, 1)
        _, tail = rest.split(DOC_END, 1)
        return head + block.rstrip("\n") + tail
    return doc_text.rstrip("\n") + "\n\n" + block
