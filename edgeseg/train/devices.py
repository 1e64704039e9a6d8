"""Checking a torch device string before any work starts (``--device`` of train and eval)."""

from __future__ import annotations

from edgeseg.errors import InputError


def check_torch_device(device: str, flag: str = "--device") -> str:
    """A torch device string this torch can use (``cpu``, ``cuda``, ``cuda:N``; ``auto`` as is),
    or ``InputError`` naming ``flag`` (e.g. ``cuda`` on a CPU-only torch)."""
    if device == "auto":
        return device
    import torch

    try:
        parsed = torch.device(device)
    except (RuntimeError, TypeError, ValueError):
        raise InputError(f"{flag}: expected cpu, cuda or cuda:N, got {device!r}") from None
    if parsed.type not in ("cpu", "cuda"):
        raise InputError(f"{flag}: expected cpu, cuda or cuda:N, got {device!r}")
    if parsed.type == "cuda":
        if not torch.cuda.is_available():
            raise InputError(f"{flag}: expected a device this torch can use, got {device!r} but "
                             f"torch {torch.__version__} sees no CUDA GPU (use --device cpu)")
        if parsed.index is not None and parsed.index >= torch.cuda.device_count():
            raise InputError(f"{flag}: expected a GPU index below {torch.cuda.device_count()}, "
                             f"got {device!r}")
    return device
