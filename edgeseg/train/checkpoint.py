"""Checkpoints: everything a run needs to continue bit-for-bit, written atomically.

A checkpoint is a plain dict of tensors and builtins, saved with ``torch.save`` through a
temporary file + rename, and read back only with ``torch.load(weights_only=True)`` — no
pickle code runs. It carries the resolved profile (and with it the preprocessing spec and
class names), so a model can be rebuilt from the checkpoint alone.
"""

from __future__ import annotations

import random
from pathlib import Path
from typing import Any

import numpy as np
import torch

from edgeseg import __version__
from edgeseg.atomic import atomic_write
from edgeseg.config.loader import profile_from_dict, profile_to_dict
from edgeseg.config.schema import Profile
from edgeseg.errors import ConfigError, InputError

CHECKPOINT_FORMAT = 1
REQUIRED_KEYS = ("format", "edgeseg_version", "profile", "model", "step")


def capture_rng_state() -> dict[str, Any]:
    """The Python, numpy and torch RNG states as weights_only-loadable data."""
    version, state, gauss = random.getstate()
    np_state = np.random.get_state()
    return {
        "python": [version, list(state), gauss],
        "numpy": {"keys": torch.from_numpy(np_state[1].astype(np.int64)), "pos": int(np_state[2]),
                  "has_gauss": int(np_state[3]), "cached_gaussian": float(np_state[4])},
        "torch": torch.get_rng_state(),
    }


def restore_rng_state(state: dict[str, Any]) -> None:
    """Inverse of ``capture_rng_state``."""
    version, python_state, gauss = state["python"]
    random.setstate((version, tuple(python_state), gauss))
    np_state = state["numpy"]
    np.random.set_state(("MT19937", np_state["keys"].numpy().astype(np.uint32), np_state["pos"],
                         np_state["has_gauss"], np_state["cached_gaussian"]))
    torch.set_rng_state(state["torch"])


def save_checkpoint(path: str | Path, *, profile: Profile, model: dict[str, torch.Tensor],
                    step: int, optimizer: dict[str, Any] | None = None,
                    scheduler: dict[str, Any] | None = None, extra: dict[str, Any] | None = None,
                    rng: dict[str, Any] | None = None,
                    ema: dict[str, torch.Tensor] | None = None) -> Path:
    """Write a checkpoint atomically: a reader or a Ctrl-C never sees a partial file.

    model / optimizer / scheduler: their ``state_dict()``s. rng: ``capture_rng_state()``
    (taken now when omitted). extra: small builtins (stage, metrics, data seeds, …).
    ema: the weight average of a run with ``train.ema_decay`` (what eval and export load).
    """
    payload = {
        "format": CHECKPOINT_FORMAT,
        "edgeseg_version": __version__,
        "profile": profile_to_dict(profile),
        "model": model,
        "step": int(step),
        "optimizer": optimizer,
        "scheduler": scheduler,
        "rng": capture_rng_state() if rng is None else rng,
        "extra": extra or {},
    }
    if ema is not None:
        payload["ema"] = ema
    return atomic_write(path, lambda tmp: torch.save(payload, tmp))


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Read a checkpoint with ``weights_only=True``; the ``profile`` entry comes back rebuilt.

    Raises ``InputError`` for a missing, foreign or damaged file, naming what is missing.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"expected a checkpoint file, got missing path {path}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises pickle/zip/runtime errors for bad files
        raise InputError(f"{path}: expected an edgeseg checkpoint readable with "
                         f"weights_only=True, got {type(err).__name__}: {err}") from None
    if not isinstance(payload, dict):
        raise InputError(f"{path}: expected a checkpoint dict, got {type(payload).__name__}")
    missing = [k for k in REQUIRED_KEYS if k not in payload]
    if missing:
        raise InputError(f"{path}: expected checkpoint keys {list(REQUIRED_KEYS)}, missing {missing}")
    if payload["format"] != CHECKPOINT_FORMAT:
        raise InputError(f"{path}: expected checkpoint format {CHECKPOINT_FORMAT}, got "
                         f"{payload['format']}")
    try:
        payload["profile"] = profile_from_dict(payload["profile"])
    except ConfigError as err:
        raise ConfigError(f"{path}: {err}") from None
    return payload


def load_trained_net(path: str | Path) -> tuple[Any, Profile, dict[str, Any]]:
    """The ``SegmentationNet`` of a checkpoint in eval mode, its profile and the payload.

    Any edgeseg checkpoint works (``RUN/model.pt``, ``RUN/<stage>/last.pt``): the network is
    rebuilt from the profile it carries and its weights are loaded strictly.
    """
    from edgeseg.model import build_model_from_profile
    from edgeseg.model.weights import load_weights

    payload = load_checkpoint(path)
    profile = payload["profile"]
    net = build_model_from_profile(profile, seed=0)
    # A stage trained with a weight average is represented by the average (docs/training.md).
    load_weights(net, payload.get("ema") or payload["model"], what=f"checkpoint {path}")
    return net.eval(), profile, payload
