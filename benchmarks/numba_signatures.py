"""List the (kernel, signature) pairs numba's on-disk cache holds under a tree, or those one tree holds and
another does not.

``python benchmarks/numba_signatures.py TREE`` prints one line per cached specialization,
``<cache index> <signature>``, of every ``__pycache__/*.nbi`` under ``TREE`` whose source stamp is current
(an index written for another version of its source file is ignored, as numba ignores it);
``python benchmarks/numba_signatures.py TREE BASE`` prints those of ``TREE`` missing from ``BASE`` (e.g.
a tree the suite ran in against a fresh copy after ``python -m pamarm.precompile``: what precompile
leaves to the suite).

The index format is numba's (``numba.core.caching.IndexDataCacheFile``, numba 0.68): a pickled numba
version, then a pickle of ``(source stamp, {(signature, target, code hash): data file name})``, the
stamp the SHA-256 digest of the source file. ``pyproject.toml`` bounds numba below 1.
"""

from __future__ import annotations

import hashlib
import pickle
import sys
from pathlib import Path

import numba  # the signatures' types unpickle into numba's


def cached(tree: Path) -> set[tuple[str, str]]:
    """``(index path relative to tree, signature)`` of every current cache entry under ``tree``."""
    found = set()
    for index in tree.rglob("__pycache__/*.nbi"):
        source = index.parent.parent / (index.name.split(".")[0] + ".py")
        with index.open("rb") as f:
            if pickle.load(f) != numba.__version__:
                continue
            stamp, overloads = pickle.loads(f.read())
        if not source.exists() or stamp != hashlib.sha256(source.read_bytes()).digest():
            continue
        found |= {(str(index.relative_to(tree)), str(key[0])) for key in overloads}
    return found


def main(argv: list[str]) -> int:
    if len(argv) not in (1, 2):
        print(__doc__.split("\n\n")[1], file=sys.stderr)
        return 2
    entries = cached(Path(argv[0]))
    if len(argv) == 2:
        entries -= cached(Path(argv[1]))
    for index, signature in sorted(entries):
        print(index, signature)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
