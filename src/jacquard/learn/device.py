"""Which torch device a learning command runs on (``--device auto|cpu|cuda``)."""

from __future__ import annotations

import torch

from jacquard.config.learn import DEVICE_CHOICES
from jacquard.errors import JacquardError


def use_threads(threads: int = 0) -> None:
    """Run torch's CPU work on ``threads`` threads (0: torch's default, one per core).

    Two runs side by side on one machine each take every core by default and slow each other down
    several times over (docs/learning.md: 75–82 minutes against 13–25 for two 1,500-iteration runs
    on two cores); one thread each is the fast way to run seeds or folds in parallel. Results
    depend on the thread count in their last bits (a sum split among threads adds in another
    order), so a run resumed on another count is no longer bit-identical to the straight one.
    """
    if threads < 0:
        raise JacquardError(f"--threads {threads}: expected 0 (torch's default) or a positive count")
    if threads:
        torch.set_num_threads(threads)


def pick_device(name: str = "auto") -> torch.device:
    """``auto``: the GPU when torch sees one, else the CPU; ``cpu``; ``cuda`` or ``cuda:N``.

    Asking for a GPU that is not there is a one-line :class:`JacquardError`, not a torch traceback
    at the first tensor moved.
    """
    text = name.strip().lower()
    if text == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if text == "cpu":
        return torch.device("cpu")
    if text == "cuda" or text.startswith("cuda:"):
        index = text.partition(":")[2]
        if index and not index.isdigit():
            raise JacquardError(f"--device {name!r}: expected cuda or cuda:N with N a GPU number")
        if not torch.cuda.is_available():
            raise JacquardError(f"--device {name}: torch sees no CUDA GPU here "
                                f"(torch {torch.__version__}); use --device cpu or auto")
        count = torch.cuda.device_count()
        if index and int(index) >= count:
            raise JacquardError(f"--device {name}: there are only {count} CUDA GPU(s) (cuda:0 to "
                                f"cuda:{count - 1})")
        return torch.device(text)
    raise JacquardError(f"--device {name!r}: expected one of {', '.join(DEVICE_CHOICES)} (or cuda:N)")
