"""The documents the repository ships say what the code does: the model file's array table lists every
array the loader checks, with its dtype and shape (docs/model_format.md)."""

from __future__ import annotations

import re

from conftest import REPO

from ppsr_ros import model


def test_the_model_format_lists_every_array_with_its_dtype_and_shape() -> None:
    text = (REPO / 'docs' / 'model_format.md').read_text()
    rows = re.findall(r'^\| `(\w+)` \| (float|int|bool) \| ([^|]+) \|', text, flags=re.M)
    documented = {name: (kind, shape.strip()) for name, kind, shape in rows}
    specs = {**model._ARRAYS, **model._PROJECTION_ARRAYS, **model._POLICY_ARRAYS, **model._POSE_ARRAYS}
    assert sorted(documented) == sorted(specs)
    kinds = {'f': 'float', 'i': 'int', 'b': 'bool'}
    for name, (kind, shape) in specs.items():
        doc_kind, doc_shape = documented[name]
        assert doc_kind == kinds[kind], name
        assert [s.strip() for s in doc_shape.split('(')[0].split('×')] == list(shape), (name, doc_shape, shape)
