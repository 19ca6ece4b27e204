// SPDX-License-Identifier: GPL-3.0-or-later
// An image opened through casacore, as CARTA's loaders open CASA images, MIRIAD and FITS,
// handed to the plugin as a carta_volume::HostImage. CARTA's own Frame would be wrapped the same
// way (its loader already holds the casacore image and a mutex for it); this is the reading half
// a test host needs, and nothing of it is in the plugin: casacore is a dependency of the
// CARTA-shaped host only.

#ifndef CARTA_VOLUME_EXAMPLES_CASACORE_IMAGE_H_
#define CARTA_VOLUME_EXAMPLES_CASACORE_IMAGE_H_

#include <casacore/casa/Arrays/Array.h>
#include <casacore/casa/Arrays/IPosition.h>
#include <casacore/casa/Arrays/Slicer.h>
#include <casacore/casa/Containers/Record.h>
#include <casacore/coordinates/Coordinates/CoordinateSystem.h>
#include <casacore/images/Images/FITSImage.h>
#include <casacore/images/Images/ImageExpr.h>
#include <casacore/images/Images/ImageExprParse.h>
#include <casacore/images/Images/ImageInterface.h>
#include <casacore/images/Images/ImageOpener.h>
#include <casacore/lattices/LEL/LatticeExpr.h>
#include <casacore/lattices/LEL/LatticeExprNode.h>

#include <cctype>
#include <charconv>
#include <cstdio>
#include <functional>
#include <limits>
#include <memory>
#include <mutex>
#include <stdexcept>
#include <string>
#include <vector>

#include "carta_volume/plugin.h"

namespace example {

class CasacoreImage : public carta_volume::HostImage {
public:
    // Opens `path` (a CASA image folder, a MIRIAD folder or a FITS file) as CARTA's loaders do:
    // `hdu` is OPEN_FILE's ("" or "0": the first; "1", or CARTA's "1: EXTNAME", another HDU of a
    // FITS file). Throws with the reason when it cannot be read as a float image of 2 to 4 axes.
    static std::shared_ptr<CasacoreImage> OpenFile(const std::string& path, const std::string& name, const std::string& hdu) {
        unsigned int hdu_number = 0;
        if (!hdu.empty()) {
            auto [end, error] = std::from_chars(hdu.data(), hdu.data() + hdu.size(), hdu_number);
            if (error != std::errc() || (end != hdu.data() + hdu.size() && *end != ':')) {
                throw std::runtime_error("HDU \"" + hdu + "\" is not an HDU number");
            }
        }
        if (hdu_number == 0) {
            std::unique_ptr<casacore::LatticeBase> lattice(casacore::ImageOpener::openImage(path));
            if (!lattice) {
                throw std::runtime_error("casacore cannot open it as an image");
            }
            if (lattice->dataType() != casacore::TpFloat) {
                throw std::runtime_error("not a float image (casacore data type " + std::to_string(lattice->dataType()) + ")");
            }
            std::unique_ptr<casacore::ImageInterface<casacore::Float>> image(
                dynamic_cast<casacore::ImageInterface<casacore::Float>*>(lattice.get()));
            if (!image) {
                throw std::runtime_error("casacore opened it as a lattice, not an image");
            }
            lattice.release();
            return std::make_shared<CasacoreImage>(std::move(image), name);
        }
        if (casacore::ImageOpener::imageType(path) != casacore::ImageOpener::FITS) {
            throw std::runtime_error("HDU " + std::to_string(hdu_number) + ": only a FITS file has HDUs");
        }
        return std::make_shared<CasacoreImage>(std::make_unique<casacore::FITSImage>(path, 0, hdu_number), name);
    }

    // An image expression (casacore's LEL, OPEN_FILE's lel_expr) over images in `directory`,
    // e.g. "2 * cube.image" or "a.image - b.image", named by its text. `allowed(path)` is the
    // host's rule for every image it reads (CARTA's: inside the top-level folder): names are
    // taken plain, relative to `directory` (a plain LEL name holds no '/'), and quoted or escaped
    // names, which could name any path, are refused before casacore opens anything; the names
    // casacore read are checked after.
    static std::shared_ptr<CasacoreImage> OpenExpression(
        const std::string& expression, const std::string& directory, const std::function<bool(const std::string&)>& allowed) {
        if (expression.find_first_of("'\"\\$~") != std::string::npos) {
            throw std::runtime_error(
                "this host reads expressions over images of the folder by their plain names; "
                "quoted, escaped, ~ or $ names are refused");
        }
        casacore::LatticeExprNode node = casacore::ImageExprParse::command(expression, directory);
        for (const casacore::String& used : casacore::ImageExprParse::getImageNames()) {
            const std::string name(used);
            if (!allowed(!name.empty() && name[0] == '/' ? name : directory + "/" + name)) {
                throw std::runtime_error("it reads an image outside the top-level folder");
            }
        }
        if (node.dataType() == casacore::TpDouble) {
            node = casacore::toFloat(node);
        }
        if (node.dataType() != casacore::TpFloat) {
            throw std::runtime_error("not a real-valued expression (casacore data type " + std::to_string(node.dataType()) + ")");
        }
        return std::make_shared<CasacoreImage>(
            std::make_unique<casacore::ImageExpr<casacore::Float>>(casacore::LatticeExpr<casacore::Float>(node), expression), expression);
    }

    CasacoreImage(std::unique_ptr<casacore::ImageInterface<casacore::Float>> image, const std::string& name)
        : _name(name), _image(std::move(image)) {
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
