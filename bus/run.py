"""Process entry of a node started by the supervisor: `python -m bus.run SPEC.json`."""
from __future__ import annotations

import json
import sys

from nodes import node_class

from .node import run_spec


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    with open(argv[0]) as f:
        spec = json.load(f)
    return run_spec(node_class(spec["type"]), spec)


if __name__ == "__main__":
    sys.exit(main())
