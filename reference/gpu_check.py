"""The PyTorch side of the GPU check (reference/gpu_check.sh): needs torch and numpy only, as a
GPU machine has them (openpifpaf is not installed there).

  fill DIR             seeded values into DIR's zeroed networks: every <basenet>.safetensors
                       (pifpaf's format) and <basenet>_*.pt (TorchScript traces of openpifpaf's
                       modules, gpu_export.py) get the same value for the same tensor name
  reference DIR NET NxHxW DEVICE
                       DIR/NET.input.npy (a seeded image-like input), DIR/NET.ref.npz (the heads
                       of the eval trace in float64 on the CPU: the reference) and
                       DIR/NET.torch.npz (float32 on DEVICE, PyTorch's own defaults)
  compare DIR NET OURS.npz LABEL
                       one JSON line: max |difference| of each head to the float64 reference
  forward DIR NET NxHxW DEVICE
                       one JSON line: median ms of an eval forward pass with the fields copied
                       to the host, as `pifpaf bench forward` times it; peak memory
  train DIR NET NxHxW DEVICE
                       one JSON line: ms per training step (forward, loss, backward, SGD with
                       Nesterov momentum) of the training trace on synthetic targets like those
                       of `pifpaf bench train-step`
  table RESULTS.jsonl  the results as a Markdown table
"""
import json
import math
import statistics
import struct
import sys
import time
import zlib
from pathlib import Path

import numpy as np
import torch


def values_for(name, shape):
    """The seeded value of a tensor, by its PyTorch name: He-scaled convolutions, BatchNorm
    statistics and affine parameters around their identity, small biases."""
    rng = np.random.default_rng(zlib.crc32(name.encode()))
    if name.endswith('running_var'):
        v = rng.uniform(0.5, 1.5, shape)
    elif name.endswith('running_mean'):
        v = rng.normal(0.0, 0.1, shape)
    elif name.endswith('weight') and len(shape) == 4:
        v = rng.normal(0.0, math.sqrt(1.0 / max(1, int(np.prod(shape[1:])))), shape)
    elif name.endswith('weight'):
        v = rng.uniform(0.5, 1.5, shape)
    else:
        v = rng.normal(0.0, 0.1, shape)
    return v.astype(np.float32)


def read_safetensors(path):
    data = path.read_bytes()
    (n,) = struct.unpack('<Q', data[:8])
    header = json.loads(data[8:8 + n])
    return data, n, header


def fill(directory):
    directory = Path(directory)
    for st in sorted(directory.glob('*.safetensors')):
        data, n, header = read_safetensors(st)
        body = bytearray(data[8 + n:])
        values = {}
        for name, info in header.items():
            if name == '__metadata__':
                continue
            assert info['dtype'] == 'F32', (name, info['dtype'])
            begin, end = info['data_offsets']
            v = values_for(name, tuple(info['shape']))
            body[begin:end] = v.tobytes()
            values[name] = v
        st.write_bytes(data[:8 + n] + bytes(body))
        basenet = st.stem
        for pt in sorted(directory.glob(basenet + '_*.pt')):
            module = torch.jit.load(str(pt), map_location='cpu')
            seen = set()
            with torch.no_grad():
                for name, tensor in list(module.named_parameters()) + list(module.named_buffers()):
                    if name.endswith('num_batches_tracked'):
                        continue
                    tensor.copy_(torch.from_numpy(values[name]))
                    seen.add(name)
            missing = sorted(set(values) - seen)
            assert not missing, f'{pt}: no tensor for {missing[:5]}'
            module.save(str(pt))
        print(json.dumps({'filled': st.name, 'tensors': len(values)}))


def shape_of(text):
    return tuple(int(v) for v in text.split('x'))


def synthetic(n, h, w):
    """The pattern of `pifpaf bench forward --size`: smooth, image-like."""
    i = np.arange(3 * h * w)
    image = (np.sin((i % w) * 0.01) + np.cos((i // w) * 0.013)).astype(np.float32).reshape(3, h, w)
    return np.ascontiguousarray(np.broadcast_to(image, (n, 3, h, w)))


def trace(directory, net, mode, shape):
    n, h, w = shape
    return Path(directory) / f'{net}_{mode}_b{n}_{h}x{w}.pt'


def setup_torch(device):
    torch.backends.cudnn.benchmark = True
    return torch.device(device)


def reference(directory, net, shape, device):
    directory = Path(directory)
    n, h, w = shape
    rng = np.random.default_rng(7)
    x = (synthetic(n, h, w) + rng.normal(0, 0.1, (n, 3, h, w))).astype(np.float32)
    np.save(directory / f'{net}.input.npy', x)
    module = torch.jit.load(str(trace(directory, net, 'eval', shape)), map_location='cpu').double()
    with torch.no_grad():
        heads = module(torch.from_numpy(x).double())
    np.savez(directory / f'{net}.ref.npz', **{f'head{i}': h.numpy() for i, h in enumerate(heads)})
    dev = setup_torch(device)
    module = torch.jit.load(str(trace(directory, net, 'eval', shape)), map_location=dev)
    with torch.no_grad():
        heads = module(torch.from_numpy(x).to(dev))
    np.savez(directory / f'{net}.torch.npz', **{f'head{i}': h.cpu().numpy() for i, h in enumerate(heads)})


def compare(directory, net, ours, label):
    ref = np.load(Path(directory) / f'{net}.ref.npz')
    got = np.load(ours)
    heads = []
    for key in sorted(ref.files):
        r, o = ref[key], got[key].astype(np.float64)
        assert r.shape == o.shape, (key, r.shape, o.shape)
        heads.append({'head': key, 'max_abs_diff': float(np.abs(r - o).max()), 'max_abs_ref': float(np.abs(r).max())})
    worst = max(h['max_abs_diff'] for h in heads)
    print(json.dumps({'check': 'parity', 'net': net, 'side': label, 'max_abs_diff': worst,
                      'within_1e-3': worst <= 1e-3, 'heads': heads}))


def synchronize(dev):
    if dev.type == 'cuda':
        torch.cuda.synchronize()


def peak_memory(dev):
    if dev.type != 'cuda':
        return None
    return {'max_allocated_mib': torch.cuda.max_memory_allocated() / 2**20,
            'max_reserved_mib': torch.cuda.max_memory_reserved() / 2**20}


def forward(directory, net, shape, device, repeat=20):
    dev = setup_torch(device)
    module = torch.jit.load(str(trace(directory, net, 'eval', shape)), map_location=dev)
    x = torch.from_numpy(synthetic(*shape)).to(dev)
    results = {}
    for tf32 in ([True, False] if dev.type == 'cuda' else [False]):
        torch.backends.cudnn.allow_tf32 = tf32
        times = []
        with torch.no_grad():
            for run in range(repeat + 3):
                synchronize(dev)
                start = time.perf_counter()
                heads = [h.cpu() for h in module(x)]
                if run >= 3:
                    times.append((time.perf_counter() - start) * 1e3)
        results['tf32' if tf32 else 'fp32'] = statistics.median(times)
    torch.backends.cudnn.allow_tf32 = True
    median = results.get('tf32', results['fp32'])
    n, h, w = shape
    print(json.dumps({'check': 'forward', 'net': net, 'side': 'pytorch', 'device': str(dev), 'input': [n, 3, h, w],
                      'median_ms': median, 'per_image_ms': median / shape[0], 'median_ms_by_precision': results,
                      'memory': peak_memory(dev)}))


def train(directory, net, shape, device, steps=10):
    dev = setup_torch(device)
    module = torch.jit.load(str(trace(directory, net, 'train', shape)), map_location=dev)
    module.train()
    x = torch.from_numpy(synthetic(*shape)).to(dev)
    with torch.no_grad():
        outputs = module(x)
    # per head: keypoint cells in a sparse grid (as `pifpaf bench train-step`), a strip ignored
    targets = []
    for out in outputs:
        b, f, c, h, w = out.shape
        yy, xx = torch.meshgrid(torch.arange(h), torch.arange(w), indexing='ij')
        grid = torch.stack([((xx * 7 + yy * 13 + k) % 29 == 0) for k in range(f)])
        known = torch.ones(f, h, w, dtype=torch.bool)
        known[:, :, 0] = False
        targets.append(((grid & known).float().to(dev), known.float().to(dev), (grid & known).float().to(dev)))
    optimizer = torch.optim.SGD(module.parameters(), lr=1e-5, momentum=0.9, nesterov=True)

    def step():
        optimizer.zero_grad()
        total = 0.0
        for out, (confidence, known, keypoint) in zip(module(x), targets):
            c = out.shape[2]
            bce = torch.nn.functional.binary_cross_entropy_with_logits(
                out[:, :, 0], confidence.expand_as(out[:, :, 0]), reduction='none')
            total = total + (bce * known).sum()
            regression = (out[:, :, 1:c] - 0.3).abs().sum(2)
            total = total + (regression * keypoint).sum()
        (total / shape[0]).backward()
        optimizer.step()
        return total

    for _ in range(2):
        step()
    synchronize(dev)
    start = time.perf_counter()
    for _ in range(steps):
        loss = step()
    loss = float(loss)
    synchronize(dev)
    per_step = (time.perf_counter() - start) * 1e3 / steps
    n, h, w = shape
    print(json.dumps({'check': 'train-step', 'net': net, 'side': 'pytorch', 'device': str(dev), 'input': [n, 3, h, w],
                      'per_step_ms': per_step, 'loss': loss, 'memory': peak_memory(dev)}))


def table(results):
    rows = [json.loads(line) for line in Path(results).read_text().splitlines() if line.strip().startswith('{')]
    out = ['| check | network | input | pifpaf | PyTorch | ratio (PyTorch / pifpaf time) |', '| --- | --- | --- | --- | --- | --- |']

    def pick(check, net, side, shape):
        for r in rows:
            if r.get('check') == check and r.get('net') == net and r.get('side') == side and r.get('input') == shape:
                return r
        return None

    for r in rows:
        if r.get('check') == 'parity':
            out.append(f"| parity {r['side']} | {r['net']} | | max abs diff {r['max_abs_diff']:.2e} to float64 | | "
                       f"{'within' if r['within_1e-3'] else 'NOT within'} 1e-3 |")
    for check, key in (('forward', 'per_image_ms'), ('train-step', 'per_step_ms')):
        for r in rows:
            if r.get('check') != check or r.get('side') != 'pifpaf':
                continue
            theirs = pick(check, r['net'], 'pytorch', r['input'])
            ours_mem = r.get('gpu_mib')
            mine = f"{r[key]:.2f} ms" + (f", {ours_mem:.0f} MiB" if ours_mem else '')
            if theirs:
                mem = theirs.get('gpu_mib')
                t = f"{theirs[key]:.2f} ms" + (f", {mem:.0f} MiB" if mem else '')
                ratio = f"{theirs[key] / r[key]:.2f}x"
            else:
                t, ratio = '', ''
            unit = 'per image' if check == 'forward' else 'per step'
            out.append(f"| {check} ({unit}) | {r['net']} | {'x'.join(map(str, r['input']))} | {mine} | {t} | {ratio} |")
    for r in rows:
        if r.get('check') == 'predict':
            torch_fps = r.get('pytorch_forward_images_per_s')
            ratio = f"{r['images_per_s'] / torch_fps:.2f}x PyTorch forward alone" if torch_fps else ''
            out.append(f"| predict end to end | {r['net']} | {r['images']} images, {r['flags']} | "
                       f"{r['images_per_s']:.1f} images/s | {torch_fps or 0:.1f} images/s (forward alone) | {ratio} |")
    print('\n'.join(out))


def main():
    command, *args = sys.argv[1:]
    if command == 'fill':
        fill(*args)
    elif command == 'reference':
        reference(args[0], args[1], shape_of(args[2]), args[3])
    elif command == 'compare':
        compare(*args)
    elif command == 'forward':
        forward(args[0], args[1], shape_of(args[2]), args[3])
    elif command == 'train':
        train(args[0], args[1], shape_of(args[2]), args[3])
    elif command == 'table':
        table(*args)
    else:
        sys.exit(f'unknown command {command}')


if __name__ == '__main__':
    main()
