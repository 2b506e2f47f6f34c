from collections.abc import Sequence
from typing import Any

__all__ = ["main", "compute"]

def compute() -> dict[str, Any]: ...
def main(argv: Sequence[str] | None = None) -> int: ...
