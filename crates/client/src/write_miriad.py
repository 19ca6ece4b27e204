# Writes a MIRIAD image of a FITS cube (float32, 3 axes, celestial x and y, a frequency z) with
# the MIRIAD I/O library casacore ships (libcasa_mirlib), as MIRIAD's own `fits op=xyin` would:
# angles in radians, frequencies in GHz. For the test hosts that open MIRIAD through casacore,
# as CARTA's loaders do. Usage: python3 write_miriad.py CUBE.fits OUT.mir
import ctypes
import ctypes.util
import math
import sys

import numpy
from casacore.images import image

source, target = sys.argv[1], sys.argv[2]

cards = {}
with open(source, "rb") as fits:
    while True:
        card = fits.read(80).decode("ascii")
        key = card[:8].strip()
        if key == "END":
            break
        if card[8:10] == "= ":
            value = card[10:].split(" /")[0].strip()
            if value.startswith("'"):
                cards[key] = value.strip("'").strip()
            elif value not in ("T", "F"):
                cards[key] = float(value)

# python-casacore gives the axes slowest first: (z, y, x), (stokes, z, y, x) for 4-D.
data = numpy.asarray(image(source).getdata(), dtype=numpy.float32)
if data.ndim == 4:
    data = data[0]
nz, ny, nx = data.shape

mir = ctypes.CDLL(ctypes.util.find_library("casa_mirlib") or "libcasa_mirlib.so")
mir.wrhdd_c.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_double]
mir.wrhda_c.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p]
tno = ctypes.c_int()
axes = (ctypes.c_int * 3)(nx, ny, nz)
mir.xyopen_c(ctypes.byref(tno), target.encode(), b"new", 3, axes)

radians = math.pi / 180.0
for axis in (1, 2, 3):
    kind = cards["CTYPE%d" % axis]
    scale = radians if axis < 3 else 1e-9  # degrees, or Hz
    mir.wrhda_c(tno, b"ctype%d" % axis, kind.encode())
    mir.wrhdd_c(tno, b"crval%d" % axis, cards["CRVAL%d" % axis] * scale)
    mir.wrhdd_c(tno, b"cdelt%d" % axis, cards["CDELT%d" % axis] * scale)
    mir.wrhdd_c(tno, b"crpix%d" % axis, cards["CRPIX%d" % axis])
if "RESTFRQ" in cards:
    mir.wrhdd_c(tno, b"restfreq", cards["RESTFRQ"] * 1e-9)
if "EQUINOX" in cards:
    mir.wrhdd_c(tno, b"epoch", cards["EQUINOX"])
if "BUNIT" in cards:
    mir.wrhda_c(tno, b"bunit", cards["BUNIT"].encode())
for key in ("BMAJ", "BMIN"):
    if key in cards:
        mir.wrhdd_c(tno, key.lower().encode(), cards[key] * radians)
if "BPA" in cards:
    mir.wrhdd_c(tno, b"bpa", cards["BPA"])

plane = (ctypes.c_int * 1)()
for z in range(nz):
    plane[0] = z + 1
    mir.xysetpl_c(tno, 1, plane)
    for y in range(ny):
        row = numpy.ascontiguousarray(data[z, y, :])
        mir.xywrite_c(tno, y + 1, row.ctypes.data_as(ctypes.POINTER(ctypes.c_float)))
mir.xyclose_c(tno)
