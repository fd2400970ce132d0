"""``python -m calib.data [NAME ...]``: print the path of each shipped paper table (no NAME: list them)."""
import sys

from . import paper_table, paper_tables
from ..errors import InputError


def main(args: list[str]) -> int:
    if not args:
        print("\n".join(paper_tables()))
        return 0
    try:
        print("\n".join(str(paper_table(a)) for a in args))
    except InputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


sys.exit(main(sys.argv[1:]))
