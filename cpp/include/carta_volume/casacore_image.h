// SPDX-License-Identifier: GPL-3.0-or-later
// A casacore image handed to the plugin as a carta_volume::HostImage: what CARTA's loaders and
// the images it makes (moment maps, PV images, fits) hold, casacore::ImageInterface<Float>. The
// host constructs it in its OnOpenFile and registers it (carta_volume/session_images.h).
//
// Header-only and needs casacore: include it only where the host already links casacore
// (CARTA does; the plugin itself never sees casacore). carta-shaped-host serves every image
// through it, so the conformance suite tests what CARTA runs.
//
// - Axes: x and y are the image's first two (the direction axes of every image CARTA opens), z
//   its spectral axis (or the first other axis longer than 1); a Stokes axis, or any other,
//   contributes one plane (`Options::stokes`, CARTA's Stokes I by default).
// - The WCS is the file's own: the spectral axis keeps its native kind and unit (a radio
//   velocity cube stays VRAD in m/s, a frequency cube FREQ in Hz), so axes and catalogues of an
//   image opened by file id agree with the same file named by path.
// - Reads: by default getSlice and getMaskSlice under this object's mutex (casacore images are
//   not thread-safe). A host whose image is read by its own threads too passes `Options::read`,
//   its read under its own lock (CARTA: Frame::GetSlicerData, which takes the frame's image
//   mutex and applies the mask): docs/integrating-with-carta.md §3a.

#ifndef CARTA_VOLUME_CASACORE_IMAGE_H_
#define CARTA_VOLUME_CASACORE_IMAGE_H_

#include <casacore/casa/Arrays/Array.h>
#include <casacore/casa/Arrays/IPosition.h>
#include <casacore/casa/Arrays/Slicer.h>
#include <casacore/casa/Containers/Record.h>
#include <casacore/coordinates/Coordinates/CoordinateSystem.h>
#include <casacore/coordinates/Coordinates/SpectralCoordinate.h>
#include <casacore/images/Images/ImageInterface.h>

#include <cctype>
#include <cstdio>
#include <functional>
#include <limits>
#include <memory>
#include <mutex>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "carta_volume/plugin.h"

namespace carta_volume {

// How a CasacoreImage is served (outside the class, so that it can be a default argument).
struct CasacoreImageOptions {
    // Fills `values` (section.length().product() floats, casacore's order: first axis fastest)
    // with the image's voxels in `section`, NaN where masked; throws to fail.
    using Reader = std::function<void(const casacore::Slicer& section, float* values)>;

    // The plane of the Stokes axis that is served (CARTA's Stokes I: 0).
    int stokes = 0;
    // The host's read under its own lock; empty: getSlice + getMaskSlice under ours.
    Reader read;
};

class CasacoreImage : public HostImage {
public:
    using Options = CasacoreImageOptions;

    // Throws std::runtime_error naming why when the image cannot be served (fewer than 2 or more
    // than 4 axes, a Stokes plane it lacks).
    CasacoreImage(std::string name, std::shared_ptr<casacore::ImageInterface<casacore::Float>> image, Options options = {})
        : _name(std::move(name)), _image(std::move(image)), _options(std::move(options)) {
        if (!_image) {
            throw std::runtime_error(_name + ": no image");
        }
        FindAxes();
        _header = FitsHeader();
    }

    rust::String Name() const override {
        return _name;
    }

    ImageShape Shape() const override {
        const casacore::IPosition shape = _image->shape();
        uint64_t z = _axis_z < 0 ? 1 : shape(_axis_z);
        return {static_cast<uint64_t>(shape(0)), static_cast<uint64_t>(shape(1)), z};
    }

    rust::Vec<HeaderEntry> Header() const override {
        rust::Vec<HeaderEntry> header;
        for (const auto& [key, value] : _header) {
            header.push_back({key, value});
        }
        return header;
    }

    void Read(const ImageRegion& region, rust::Slice<float> out) const override {
        const casacore::Slicer section = Section(region);
        if (static_cast<size_t>(section.length().product()) != out.size()) {
            throw std::logic_error("the region's voxels and the buffer's length differ");
        }
        // Axes other than x, y and z have length 1 in the section, so casacore's order (first
        // axis fastest) is the plugin's: x fastest, then y, then z.
        if (_options.read) {
            _options.read(section, out.data());
            return;
        }
        casacore::Array<casacore::Float> values;
        casacore::Array<casacore::Bool> mask;
        {
            std::lock_guard<std::mutex> lock(_mutex);
            _image->getSlice(values, section);
            if (_image->isMasked()) {
                _image->getMaskSlice(mask, section);
            }
        }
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

    // The box of `region` in the image's own axes: x, y, z as asked, the served plane of every
    // other axis.
    casacore::Slicer Section(const ImageRegion& region) const {
        const size_t ndim = _image->ndim();
        casacore::IPosition start(ndim, 0), length(ndim, 1);
        if (_axis_stokes >= 0) {
            start(_axis_stokes) = _options.stokes;
        }
        start(0) = region.x0;
        length(0) = region.x1 - region.x0;
        start(1) = region.y0;
        length(1) = region.y1 - region.y0;
        if (_axis_z >= 0) {
            start(_axis_z) = region.z0;
            length(_axis_z) = region.z1 - region.z0;
        }
        return casacore::Slicer(start, length);
    }

private:
    void FindAxes() {
        const casacore::IPosition shape = _image->shape();
        if (shape.size() < 2 || shape.size() > 4) {
            throw std::runtime_error(std::to_string(shape.size()) + " axes; the 3-D view serves images of 2 to 4");
        }
        const casacore::CoordinateSystem& coordinates = _image->coordinates();
        int spectral = coordinates.spectralAxisNumber(false);
        _axis_stokes = coordinates.polarizationAxisNumber(false);
        if (spectral >= 2) {
            _axis_z = spectral;
        } else {
            for (size_t axis = 2; axis < shape.size(); ++axis) {
                if (static_cast<int>(axis) != _axis_stokes && (shape(axis) > 1 || _axis_z < 0)) {
                    _axis_z = static_cast<int>(axis);
                    if (shape(axis) > 1) {
                        break;
                    }
                }
            }
        }
        if (_axis_stokes >= 0 && (_options.stokes < 0 || _options.stokes >= shape(_axis_stokes))) {
            throw std::runtime_error("Stokes plane " + std::to_string(_options.stokes) + " of " + std::to_string(shape(_axis_stokes)));
        }
    }

    // The spectral axis as the file has it: toFITSHeader's "prefer velocity" and "prefer
    // wavelength" from the coordinate's native kind (false, false would turn a VRAD cube into
    // FREQ in Hz).
    void NativeSpectralKind(bool& velocity, bool& optical, bool& wavelength, bool& air) const {
        velocity = optical = wavelength = air = false;
        const casacore::CoordinateSystem& coordinates = _image->coordinates();
        int index = coordinates.findCoordinate(casacore::Coordinate::SPECTRAL);
        if (index < 0) {
            return;
        }
        switch (coordinates.spectralCoordinate(index).nativeType()) {
            case casacore::SpectralCoordinate::VOPT:
                optical = true;
                [[fallthrough]];
            case casacore::SpectralCoordinate::VRAD:
            case casacore::SpectralCoordinate::BETA:
                velocity = true;
                break;
            case casacore::SpectralCoordinate::AWAV:
                air = true;
                [[fallthrough]];
            case casacore::SpectralCoordinate::WAVE:
                wavelength = true;
                break;
            default:
                break;
        }
    }

    // The WCS of x, y and z as FITS cards hold it (CTYPE1..3, CRVAL…, strings with their quotes),
    // the brightness unit and the scalars the plugin's axes use.
    std::vector<std::pair<std::string, std::string>> FitsHeader() const {
        std::vector<std::pair<std::string, std::string>> header;
        casacore::Record record;
        casacore::IPosition shape = _image->shape();
        bool velocity, optical, wavelength, air;
        NativeSpectralKind(velocity, optical, wavelength, air);
        if (!_image->coordinates().toFITSHeader(record, shape, true, 'c', true, velocity, optical, wavelength, air)) {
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
    std::shared_ptr<casacore::ImageInterface<casacore::Float>> _image;
    Options _options;
    int _axis_z = -1;
    int _axis_stokes = -1;
    std::vector<std::pair<std::string, std::string>> _header;
    mutable std::mutex _mutex;
};

} // namespace carta_volume

#endif // CARTA_VOLUME_CASACORE_IMAGE_H_
