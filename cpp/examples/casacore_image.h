// An image opened through casacore, as CARTA's loaders open CASA images, MIRIAD and FITS,
// handed to the plugin as a carta_volume::HostImage. CARTA's own Frame would be wrapped the same
// way (its loader already holds the casacore image and a mutex for it); this is the reading half
// a test host needs, and nothing of it is in the plugin: casacore is a dependency of the
// CARTA-shaped host only.

#ifndef CARTA_VOLUME_EXAMPLES_CASACORE_IMAGE_H_
#define CARTA_VOLUME_EXAMPLES_CASACORE_IMAGE_H_

#include <cctype>
#include <cstdio>
#include <limits>
#include <memory>
#include <mutex>
#include <stdexcept>
#include <string>
#include <vector>

#include <casacore/casa/Arrays/Array.h>
#include <casacore/casa/Arrays/IPosition.h>
#include <casacore/casa/Arrays/Slicer.h>
#include <casacore/casa/Containers/Record.h>
#include <casacore/coordinates/Coordinates/CoordinateSystem.h>
#include <casacore/images/Images/ImageInterface.h>
#include <casacore/images/Images/ImageOpener.h>

#include "carta_volume/plugin.h"

namespace example {

class CasacoreImage : public carta_volume::HostImage {
public:
    // Opens `path` (a CASA image folder, a MIRIAD folder or a FITS file); throws with casacore's
    // reason when it cannot be read as a float image of two to four axes.
    CasacoreImage(const std::string& path, const std::string& name) : _name(name) {
        std::unique_ptr<casacore::LatticeBase> lattice(casacore::ImageOpener::openImage(path));
        if (!lattice) {
            throw std::runtime_error("casacore cannot open it as an image");
        }
        if (lattice->dataType() != casacore::TpFloat) {
            throw std::runtime_error("not a float image (casacore data type " + std::to_string(lattice->dataType()) + ")");
        }
        _image.reset(dynamic_cast<casacore::ImageInterface<casacore::Float>*>(lattice.release()));
        if (!_image) {
            throw std::runtime_error("casacore opened it as a lattice, not an image");
        }
        FindAxes();
        _header = FitsHeader();
        // casacore opens lazily: a truncated file opens and fails at its first read. Its last
        // voxel read now refuses it at OPEN_FILE, where the user learns why.
        casacore::IPosition last = _image->shape() - 1;
        _image->getAt(last);
    }

    rust::String Name() const override {
        return _name;
    }

    carta_volume::ImageShape Shape() const override {
        const casacore::IPosition shape = _image->shape();
        uint64_t z = _axis_z < 0 ? 1 : shape(_axis_z);
        return {static_cast<uint64_t>(shape(0)), static_cast<uint64_t>(shape(1)), z};
    }

    rust::Vec<carta_volume::HeaderEntry> Header() const override {
        rust::Vec<carta_volume::HeaderEntry> header;
        for (const auto& [key, value] : _header) {
            header.push_back({key, value});
        }
        return header;
    }

    // casacore's images are not thread-safe: one read at a time, as CARTA's loader mutex does.
    void Read(const carta_volume::ImageRegion& region, rust::Slice<float> out) const override {
        const size_t ndim = _image->ndim();
        casacore::IPosition start(ndim, 0), length(ndim, 1);
        start(0) = region.x0;
        length(0) = region.x1 - region.x0;
        start(1) = region.y0;
        length(1) = region.y1 - region.y0;
        if (_axis_z >= 0) {
            start(_axis_z) = region.z0;
            length(_axis_z) = region.z1 - region.z0;
        }
        if (static_cast<size_t>(length.product()) != out.size()) {
            throw std::logic_error("the region's voxels and the buffer's length differ");
        }
        casacore::Array<casacore::Float> values;
        casacore::Array<casacore::Bool> mask;
        {
            std::lock_guard<std::mutex> lock(_mutex);
            casacore::Slicer section(start, length);
            _image->getSlice(values, section);
            if (_image->isMasked()) {
                _image->getMaskSlice(mask, section);
            }
        }
        // Axes other than x, y and z have length 1 here, so casacore's order (first axis
        // fastest) is the plugin's: x fastest, then y, then z.
        bool delete_values = false, delete_mask = false;
        const casacore::Float* data = values.getStorage(delete_values);
        const casacore::Bool* valid = mask.empty() ? nullptr : mask.getStorage(delete_mask);
        for (size_t i = 0; i < out.size(); ++i) {
            out[i] = valid && !valid[i] ? std::numeric_limits<float>::quiet_NaN() : data[i];
        }
        values.freeStorage(data, delete_values);
        if (valid) {
            mask.freeStorage(valid, delete_mask);
        }
    }

private:
    // x and y are casacore's first two axes (the direction axes of every image CARTA opens);
    // z is the spectral axis, or the first other axis longer than 1. A Stokes axis, or any
    // other, contributes its first plane (CARTA's default Stokes).
    void FindAxes() {
        const casacore::IPosition shape = _image->shape();
        if (shape.size() < 2 || shape.size() > 4) {
            throw std::runtime_error(std::to_string(shape.size()) + " axes; this host reads images of 2 to 4");
        }
        const casacore::CoordinateSystem& coordinates = _image->coordinates();
        int spectral = coordinates.spectralAxisNumber(false);
        int stokes = coordinates.polarizationAxisNumber(false);
        if (spectral >= 2) {
            _axis_z = spectral;
        } else {
            for (size_t axis = 2; axis < shape.size(); ++axis) {
                if (static_cast<int>(axis) != stokes && (shape(axis) > 1 || _axis_z < 0)) {
                    _axis_z = static_cast<int>(axis);
                    if (shape(axis) > 1) {
                        break;
                    }
                }
            }
        }
    }

    // The WCS of x, y and z as FITS cards hold it (CTYPE1..3, CRVAL…, strings with their quotes),
    // the brightness unit and the scalars the plugin's axes use; CARTA's FileInfoExtended has
    // the same entries.
    std::vector<std::pair<std::string, std::string>> FitsHeader() const {
        std::vector<std::pair<std::string, std::string>> header;
        casacore::Record record;
        casacore::IPosition shape = _image->shape();
        // Frequency stays frequency (preferVelocity false), as the file has it.
        if (!_image->coordinates().toFITSHeader(record, shape, true, 'c', true, false)) {
            return header; // casacore could not write a WCS: the plugin shows pixel axes
        }
        auto quoted = [](std::string text) {
            text.erase(text.find_last_not_of(' ') + 1); // casacore pads units to eight characters
            return "'" + text + "'";
        };
        auto number = [](double value) {
            char text[32];
            std::snprintf(text, sizeof(text), "%.17G", value);
            return std::string(text);
        };
        const int axes[3] = {0, 1, _axis_z};
        for (int out = 0; out < 3; ++out) {
            int axis = axes[out];
            if (axis < 0) {
                continue;
            }
            std::string n = std::to_string(out + 1);
            if (record.isDefined("ctype")) {
                header.emplace_back("CTYPE" + n, quoted(record.asArrayString("ctype")(casacore::IPosition(1, axis))));
            }
            for (const char* key : {"crval", "cdelt", "crpix"}) {
                if (record.isDefined(key)) {
                    header.emplace_back(Upper(key) + n, number(record.asArrayDouble(key)(casacore::IPosition(1, axis))));
                }
            }
            if (record.isDefined("cunit")) {
                header.emplace_back("CUNIT" + n, quoted(record.asArrayString("cunit")(casacore::IPosition(1, axis))));
            }
        }
        for (const char* key : {"restfrq", "restfreq"}) {
            if (record.isDefined(key) && record.dataType(key) == casacore::TpDouble) {
                header.emplace_back("RESTFRQ", number(record.asDouble(key)));
                break;
            }
        }
        for (const char* key : {"specsys", "radesys"}) {
            if (record.isDefined(key) && record.dataType(key) == casacore::TpString) {
                header.emplace_back(Upper(key), quoted(record.asString(key)));
            }
        }
        if (record.isDefined("equinox") && record.dataType("equinox") == casacore::TpDouble) {
            header.emplace_back("EQUINOX", number(record.asDouble("equinox")));
        }
        std::string unit = _image->units().getName();
        if (!unit.empty()) {
            header.emplace_back("BUNIT", quoted(unit));
        }
        return header;
    }

    static std::string Upper(std::string key) {
        for (auto& c : key) {
            c = static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
        }
        return key;
    }

    std::string _name;
    std::unique_ptr<casacore::ImageInterface<casacore::Float>> _image;
    int _axis_z = -1;
    std::vector<std::pair<std::string, std::string>> _header;
    mutable std::mutex _mutex;
};

} // namespace example

#endif // CARTA_VOLUME_EXAMPLES_CASACORE_IMAGE_H_
