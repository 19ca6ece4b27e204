"""Decodes the ZFP streams of brick payloads with zfpy, an independent implementation.

Usage: python3 zfpy_decode.py DIR

DIR holds, per case, NAME.payload (a binary brick payload) and NAME.expected (the values this
project's decoder produced, little-endian float32, x fastest). For every finite voxel zfpy
must produce the same bits. Exits non-zero on any difference.
"""

import pathlib
import struct
import sys

import numpy as np
import zfpy


def decode(payload: bytes) -> np.ndarray:
    magic, version, codec, mode, _ = struct.unpack_from("<4sBBBB", payload, 0)
    assert magic == b"CVBK" and version == 1 and codec == 1, (magic, version, codec)
    (parameter,) = struct.unpack_from("<d", payload, 8)
    nx, ny, nz, nan_runs, inf_runs, _sign_bytes, stream_bytes = struct.unpack_from("<7I", payload, 16)
    offset = 44 + 4 * (nan_runs + inf_runs)
    stream = payload[offset : offset + stream_bytes]
    kwargs = {1: {"precision": int(parameter)}, 2: {"tolerance": parameter}, 3: {"rate": parameter}}[mode]
    return zfpy._decompress(stream, zfpy.type_float, [nz, ny, nx], **kwargs)


def main() -> int:
    folder = pathlib.Path(sys.argv[1])
    cases = sorted(folder.glob("*.payload"))
    failures = 0
    for case in cases:
        ours = np.fromfile(case.with_suffix(".expected"), dtype="<f4")
        theirs = decode(case.read_bytes()).astype("<f4").ravel()
        finite = np.isfinite(ours)
        same = np.array_equal(ours[finite].view("<u4"), theirs[finite].view("<u4"))
        print(f"{case.stem}: {finite.sum()} finite voxels, {'identical' if same else 'DIFFERENT'}")
        failures += not same
    print(f"{len(cases) - failures} passed, {failures} failed")
    return 1 if failures or not cases else 0


if __name__ == "__main__":
    sys.exit(main())
