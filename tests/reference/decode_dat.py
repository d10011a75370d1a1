"""Decode a Shima DAT with the third-party decoder (PyPI `knitout-to-dat-python`).

Usage: python decode_dat.py <program.dat> <decoded.k>

Runs `Dat_to_Knitout_Converter` on the DAT and writes the knitout it reads back. The decoder
raises (and this script exits non-zero) when it cannot read the DAT; the integration test then
compares the decoded knitout with knitd's program.k operation by operation.
"""

import sys

from knitout_to_dat_python.dat_file_structure.Dat_to_Knitout_Converter import Dat_to_Knitout_Converter


def main() -> int:
    if len(sys.argv) != 3:
        print(__doc__, file=sys.stderr)
        return 2
    converter = Dat_to_Knitout_Converter(sys.argv[1])
    converter.write_knitout(sys.argv[2])
    return 0


if __name__ == "__main__":
    sys.exit(main())
