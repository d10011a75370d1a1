"""Run a knitout program on the third-party knitout virtual machine (PyPI `knitout-interpreter`).

Usage: python run_knitout_vm.py <program.k>

Executes the program with full validation (any machine-state violation raises, and the script
exits non-zero with the error) and prints each warning the virtual machine gave, one per line
as `warning: <category> <message>`, for the integration test to read.
"""

import sys
import warnings

from knitout_interpreter.run_knitout import run_knitout


def main() -> int:
    if len(sys.argv) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        run_knitout(sys.argv[1])
    for w in caught:
        print("warning:", w.category.__name__, " ".join(str(w.message).split()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
