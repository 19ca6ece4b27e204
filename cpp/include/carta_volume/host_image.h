// SPDX-License-Identifier: GPL-3.0-or-later
// An image the host opened, handed to the plugin: CARTA's Frame with its loader (casacore for
// CASA images, MIRIAD and FITS; HDF5; the images it made, such as moment maps), registered in a
// session under CARTA's file_id with Session::RegisterImage and released with ReleaseImage on
// CLOSE_FILE. The plugin makes levels, bricks, statistics and stills from its box reads.

#ifndef CARTA_VOLUME_HOST_IMAGE_H_
#define CARTA_VOLUME_HOST_IMAGE_H_

#include <cstdint>

#include "rust/cxx.h"

namespace carta_volume {

// Defined by the bridge (carta-volume-bridge/src/lib.rs.h): {x, y, z}, {key, value}, and a
// half-open box {x0, x1, y0, y1, z0, z1} in full-resolution voxels.
struct ImageShape;
struct HeaderEntry;
struct ImageRegion;

class HostImage {
public:
    virtual ~HostImage() = default;

    // The name messages and logs give it (CARTA: the file name). Called once, at RegisterImage.
    virtual rust::String Name() const = 0;

    // {x, y, z}: the two celestial axes and the spectral one; a host whose image has more axes
    // (CARTA's Stokes) hands one plane of them. Called once, at RegisterImage.
    virtual ImageShape Shape() const = 0;

    // FITS-style header entries, the value as a FITS card writes it ("'deg'" with its quotes,
    // "1.42040575E+09"): CARTA's FileInfoExtended has them for every format. Called once.
    virtual rust::Vec<HeaderEntry> Header() const = 0;

    // Fills `out` with the voxels of `region`, z slowest and x fastest, NaN for blanks; `out`
    // holds exactly the box's voxels and every one must be written. Called from the plugin's
    // worker threads, several at once: none starts after ReleaseImage returns, but one that had
    // started finishes after it, so the image stays valid while the plugin holds its shared_ptr.
    // The host makes it thread-safe (CARTA: the loader's image mutex). Throw to fail: the plugin
    // answers the request with an Error carrying what() and the file id.
    virtual void Read(const ImageRegion& region, rust::Slice<float> out) const = 0;
};

} // namespace carta_volume

#endif // CARTA_VOLUME_HOST_IMAGE_H_
