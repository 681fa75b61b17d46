"""The predictor's checkpoint file: one torch payload with the raster, model and training configs
and the weights (format "pdrl-predictor", version 1)."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path
from typing import Any

import torch

from highd2sumo.atomic import atomic_path
from pdrl.predictor.bev import BevConfig
from pdrl.predictor.model import AttentionCNN, ModelConfig

CHECKPOINT_FORMAT = "pdrl-predictor"
CHECKPOINT_VERSION = 1


def save_checkpoint(path: Path, model: AttentionCNN, cfg: Any, extra: dict) -> None:
    """Write ``model`` with the training config ``cfg`` (a dataclass with a ``bev`` field, as
    :class:`pdrl.predictor.train.PredictorTrainConfig`) and ``extra`` fields, atomically."""
    payload = {
        "format": CHECKPOINT_FORMAT,
        "version": CHECKPOINT_VERSION,
        "bev": cfg.bev.to_dict(),
        "model": model.cfg.to_dict(),
        "train": {k: v for k, v in asdict(cfg).items() if k != "bev"},
        "state_dict": model.state_dict(),
        **extra,
    }
    with atomic_path(Path(path)) as tmp:
        torch.save(payload, tmp)


def load_checkpoint(path: str | Path) -> tuple[AttentionCNN, BevConfig, dict]:
    """The model (eval mode), its BevConfig and the whole payload; clear errors for a missing or
    foreign checkpoint."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(
            f"predictor checkpoint {path} not found; train one with `pdrl predictor train`"
        )
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any unpickling problem means "not our checkpoint"
        raise ValueError(f"{path}: not a predictor checkpoint ({type(exc).__name__}: {exc})") from None
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(
            f"{path}: not a predictor checkpoint (field 'format' should be '{CHECKPOINT_FORMAT}')"
        )
    if payload.get("version") != CHECKPOINT_VERSION:
        raise ValueError(
            f"{path}: checkpoint version {payload.get('version')}; expected {CHECKPOINT_VERSION}"
        )
    bev = BevConfig.from_dict(payload["bev"])
    mcfg = ModelConfig.from_dict(payload["model"])
    if mcfg.channels != bev.channels or mcfg.rows != bev.rows or mcfg.cols != bev.cols:
        raise ValueError(
            f"{path}: model input {mcfg.channels}x{mcfg.rows}x{mcfg.cols} does not match its raster {bev.shape}"
        )
    model = AttentionCNN(mcfg)
    try:
        model.load_state_dict(payload["state_dict"])
    except RuntimeError as exc:
        raise ValueError(f"{path}: weights do not match the model they declare: {exc}") from None
    return model.eval(), bev, payload
