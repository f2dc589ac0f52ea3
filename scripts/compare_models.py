"""Compare two model files array by array (no rclpy).

    python scripts/compare_models.py A.npz B.npz [--meta]

Prints one line per array: identical, or its largest difference; arrays only one file has; and, with
``--meta``, the meta fields that differ. Exit status 0 when every array is bit-identical (the meta
holds timings and paths, so it is compared only when asked), 1 when one differs, 2 when a file
cannot be read. Used for the record in ``results/model_identity.md``.
"""

from __future__ import annotations

import argparse
import json
import sys
import zipfile

import numpy as np


def load(path: str) -> dict[str, np.ndarray]:
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile) as exc:
        raise SystemExit(f'compare_models: {path}: cannot read: {exc}') from None


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('a')
    parser.add_argument('b')
    parser.add_argument('--meta', action='store_true', help='also list the meta fields that differ')
    args = parser.parse_args()
    try:
        a, b = load(args.a), load(args.b)
    except SystemExit as exc:
        print(exc, file=sys.stderr)
        return 2
    same = True
    for key in sorted(set(a) | set(b)):
        if key == 'meta':
            continue
        if key not in a or key not in b:
            print(f'{key:24s} only in {args.a if key in a else args.b}')
            same = False
            continue
        x, y = a[key], b[key]
        if x.shape != y.shape or x.dtype != y.dtype:
            print(f'{key:24s} {x.dtype}{list(x.shape)} against {y.dtype}{list(y.shape)}')
            same = False
        elif np.array_equal(x, y):
            print(f'{key:24s} {x.dtype}{list(x.shape)} identical')
        else:
            diff = np.max(np.abs(x.astype(np.float64) - y.astype(np.float64))) if x.dtype.kind in 'fiub' else 'n/a'
            print(f'{key:24s} {x.dtype}{list(x.shape)} differs, max |difference| {diff:.3g}'
                  if diff != 'n/a' else f'{key:24s} differs')
            same = False
    if args.meta and 'meta' in a and 'meta' in b:
        ma, mb = json.loads(str(a['meta'])), json.loads(str(b['meta']))
        for key in sorted(set(ma) | set(mb)):
            if ma.get(key) != mb.get(key):
                print(f'meta.{key} differs')
    print('all arrays bit-identical' if same else 'the arrays differ')
    return 0 if same else 1


if __name__ == '__main__':
    sys.exit(main())
