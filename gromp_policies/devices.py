"""Checking a torch device before work starts: one clear error instead of torch's own."""

from __future__ import annotations

from typing import Any

__all__ = ["check_device"]


def check_device(device: Any) -> Any:
    """``torch.device(device)``, refused with a ``ValueError`` naming it when it is not a device
    name or is not usable here (CUDA or MPS absent from this torch build or machine).

    Example:
        >>> check_device("cpu")
        device(type='cpu')
    """
    import torch

    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError) as err:
        raise ValueError(
            f"device must be a torch device such as 'cpu' or 'cuda:0', got {device!r} ({err})"
        ) from None
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            build = "without CUDA" if torch.version.cuda is None else "with CUDA, but no GPU"
            raise ValueError(
                f"device {device!r}: this torch ({torch.__version__}) is built {build} here; "
                "use 'cpu', or install a CUDA build of torch on a machine with a GPU"
            )
        if dev.index is not None and dev.index >= torch.cuda.device_count():
            raise ValueError(
                f"device {device!r}: only {torch.cuda.device_count()} CUDA device(s) here"
            )
    elif dev.type == "mps" and not torch.backends.mps.is_available():
        raise ValueError(f"device {device!r}: MPS is not available here")
    return dev
