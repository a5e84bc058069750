"""Describe an openpifpaf checkpoint (reference side) as a small JSON fixture for pifpaf's loader.

Loads an openpifpaf 0.13.11 checkpoint with ``torch.load`` (a full unpickle: it executes the
pickle's code and imports ``openpifpaf`` on its own while doing so) and writes a JSON
description of it, without any full tensor values:

- ``file``: the checkpoint's basename;
- ``tensors``: one entry per ``checkpoint['model'].state_dict()`` key, in state_dict order:
  ``name``, ``dtype`` (torch dtype without the ``torch.`` prefix: ``float32``, ``int64``, ...),
  ``shape``, ``sum`` (sum of all values accumulated in float64) and ``first`` (the first up to
  4 values of the flattened tensor, as floats);
- ``head_metas``: one entry per head in ``model.head_nets``, in order: ``class`` (the head meta's
  class name: ``Cif``, ``Caf``, ``TSingleImageCif``, ``Tcaf``, ...) plus every dataclass field of
  ``head.meta`` (numpy arrays become nested lists, tuples lists; non-finite floats become the
  strings ``"inf"``, ``"-inf"``, ``"nan"`` so the file stays strict JSON). The extra key
  ``derived`` holds what is not a dataclass field but a decoder needs: the properties
  ``n_fields`` and ``stride`` and the class variables ``n_confidences``, ``n_vectors``,
  ``n_scales``, ``vector_offsets``;
- ``batchnorm_eps``: the sorted distinct ``eps`` values of all ``torch.nn.BatchNorm2d`` modules
  of the model (``batchnorm_momentum`` likewise, for information);
- ``epoch``: ``checkpoint['epoch']`` if present, else ``null``;
- ``meta_keys``: the sorted keys of ``checkpoint['meta']`` if it is a dict, else ``null``;
- ``checkpoint_keys``: the sorted top-level keys of the checkpoint dict;
- ``openpifpaf``, ``torch``: the versions that read the file.

Run with the reference environment's Python (one checkpoint per run):

    /root/.cache/pifpaf-reference/bin/python reference/checkpoint_fixture.py CHECKPOINT OUT.json

for instance, from the repository root:

    /root/.cache/pifpaf-reference/bin/python reference/checkpoint_fixture.py \\
        /work/shared/reference/fixtures/network/shufflenetv2k16/shufflenetv2k16.pkl \\
        reference/fixtures/checkpoints/shufflenetv2k16.json

With ``--out-dir DIR`` instead of ``OUT.json`` it writes ``DIR/<checkpoint stem>.json``. It needs
only ``torch`` and ``openpifpaf==0.13.11`` (CPU; no data, no network).
"""

import argparse
import dataclasses
import json
import math
import pathlib
import sys

import numpy as np
import torch


def jsonable(value):
    """Head meta field value -> strict JSON value."""
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, np.generic):
        return jsonable(value.item())
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, float) and not math.isfinite(value):
        return 'nan' if math.isnan(value) else ('inf' if value > 0 else '-inf')
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    raise TypeError(f'no JSON form for {type(value).__name__}: {value!r}')


def tensor_entry(name, tensor):
    t = tensor.detach().cpu()
    flat = t.reshape(-1)
    return {
        'name': name,
        'dtype': str(t.dtype).replace('torch.', ''),
        'shape': list(t.shape),
        'sum': float(flat.to(torch.float64).sum().item()) if flat.numel() else 0.0,
        'first': [float(v) for v in flat[:4].to(torch.float64).tolist()],
    }


def head_meta_entry(meta):
    entry = {'class': type(meta).__name__}
    for f in dataclasses.fields(meta):
        if f.name == 'class':
            raise ValueError('head meta field named "class" would clash')
        entry[f.name] = jsonable(getattr(meta, f.name))
    entry['derived'] = {
        'n_fields': meta.n_fields,
        'stride': meta.stride,
        'n_confidences': meta.n_confidences,
        'n_vectors': meta.n_vectors,
        'n_scales': meta.n_scales,
        'vector_offsets': jsonable(meta.vector_offsets),
    }
    return entry


def describe(path):
    # torch 2.0.1 defaults to weights_only=False; say it anyway: this needs the full unpickler
    checkpoint = torch.load(path, map_location='cpu', weights_only=False)
    import openpifpaf  # already imported by the unpickler; only read for its version
    model = checkpoint['model']
    bns = [m for m in model.modules() if isinstance(m, torch.nn.BatchNorm2d)]
    meta = checkpoint.get('meta')
    return {
        'file': pathlib.Path(path).name,
        'openpifpaf': openpifpaf.__version__,
        'torch': torch.__version__,
        'checkpoint_keys': sorted(checkpoint.keys()),
        'model_class': type(model).__module__ + '.' + type(model).__name__,
        'epoch': jsonable(checkpoint.get('epoch')),
        'meta_keys': sorted(meta.keys()) if isinstance(meta, dict) else None,
        'batchnorm_eps': sorted({float(m.eps) for m in bns}),
        'batchnorm_momentum': sorted({m.momentum for m in bns},
                                     key=lambda v: (v is None, v or 0.0)),
        'n_batchnorm2d': len(bns),
        'head_metas': [head_meta_entry(h.meta) for h in model.head_nets],
        'tensors': [tensor_entry(k, v) for k, v in model.state_dict().items()],
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n', 1)[0])
    parser.add_argument('checkpoint')
    parser.add_argument('out', nargs='?', help='output JSON file')
    parser.add_argument('--out-dir', help='write OUT_DIR/<checkpoint stem>.json instead')
    args = parser.parse_args()
    if (args.out is None) == (args.out_dir is None):
        parser.error('give exactly one of OUT and --out-dir')
    torch.set_num_threads(1)
    out = (pathlib.Path(args.out) if args.out else
           pathlib.Path(args.out_dir) / (pathlib.Path(args.checkpoint).stem + '.json'))
    description = describe(args.checkpoint)
    out.parent.mkdir(parents=True, exist_ok=True)
    with open(out, 'w') as f:
        json.dump(description, f, indent=1, allow_nan=False)
        f.write('\n')
    print(json.dumps({'out': str(out), 'bytes': out.stat().st_size,
                      'tensors': len(description['tensors']),
                      'head_metas': [h['class'] for h in description['head_metas']],
                      'batchnorm_eps': description['batchnorm_eps']}), file=sys.stderr)


if __name__ == '__main__':
    main()
