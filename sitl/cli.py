"""Entry point of `swarmpilot-sitl`, the simulated vehicles."""

from __future__ import annotations

import sys
from collections.abc import Sequence


def main(argv: Sequence[str] | None = None) -> int:
    print("swarmpilot-sitl: the simulator is not implemented yet (issue 6)", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
