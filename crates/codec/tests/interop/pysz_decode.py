"""Decodes the SZ3 streams of brick payloads with pysz, SZ3's own decoder.

Usage: python3 pysz_decode.py DIR

DIR holds, per case, NAME.payload (a binary brick payload of codec kind 2, SZ3) and
NAME.expected (the values this project's decoder produced, little-endian float32, x fastest).
For every finite voxel pysz must produce the same bits. Exits non-zero on any difference.
"""

import pathlib
import struct
import sys

import numpy as np
import pysz


def decode(payload: bytes) -> np.ndarray:
    magic, version, codec, mode, _ = struct.unpack_from("<4sBBBB", payload, 0)
    assert magic == b"CVBK" and version == 1 and codec == 2 and mode == 2, (magic, version, codec, mode)
    nx, ny, nz, _nan_runs, _inf_runs, sign_bytes, stream_bytes = struct.unpack_from("<7I", payload, 16)
    # The stream ends where the sign bits start (the runs before it may be zstd-compressed).
    end = len(payload) - sign_bytes
    stream = np.frombuffer(payload[end - stream_bytes : end], dtype=np.uint8).copy()
    values, config = pysz.sz.decompress(stream, np.float32, (nz, ny, nx))
    return values, str(config.cmprAlgo)


def main() -> int:
    folder = pathlib.Path(sys.argv[1])
    cases = sorted(folder.glob("*.payload"))
    failures = 0
    algorithms = {}
    for case in cases:
        ours = np.fromfile(case.with_suffix(".expected"), dtype="<f4")
        theirs, algorithm = decode(case.read_bytes())
        theirs = theirs.astype("<f4").ravel()
        algorithms[algorithm] = algorithms.get(algorithm, 0) + 1
        finite = np.isfinite(ours)
        same = np.array_equal(ours[finite].view("<u4"), theirs[finite].view("<u4"))
        print(f"{case.stem} ({algorithm}): {finite.sum()} finite voxels, {'identical' if same else 'DIFFERENT'}")
        failures += not same
    # The streams the test writes must exercise both layouts our decoder reads.
    print("algorithms:", ", ".join(f"{k} {v}" for k, v in sorted(algorithms.items())))
    print(f"{len(cases) - failures} passed, {failures} failed")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
