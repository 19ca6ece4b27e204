// SPDX-License-Identifier: GPL-3.0-or-later
// How carta-shaped-host opens images through casacore, as CARTA's loaders open CASA images,
// MIRIAD and FITS, and its image expressions: into the shipped carta_volume::CasacoreImage
// (carta_volume/casacore_image.h), which CARTA constructs over its own loaders' images. Only the
// opening is here; casacore is a dependency of this test host, never the plugin's.

#ifndef CARTA_VOLUME_EXAMPLES_CASACORE_IMAGE_H_
#define CARTA_VOLUME_EXAMPLES_CASACORE_IMAGE_H_

#include <casacore/images/Images/FITSImage.h>
#include <casacore/images/Images/ImageExpr.h>
#include <casacore/images/Images/ImageExprParse.h>
#include <casacore/images/Images/ImageInterface.h>
#include <casacore/images/Images/ImageOpener.h>
#include <casacore/lattices/LEL/LatticeExpr.h>
#include <casacore/lattices/LEL/LatticeExprNode.h>

#include <charconv>
#include <functional>
#include <memory>
#include <stdexcept>
#include <string>

#include "carta_volume/casacore_image.h"

namespace example {

using Image = casacore::ImageInterface<casacore::Float>;

// casacore opens lazily: a truncated file opens and fails at its first read. Its last voxel
// read now refuses it at OPEN_FILE, where the user learns why.
inline std::shared_ptr<carta_volume::CasacoreImage> Served(std::shared_ptr<Image> image, const std::string& name) {
    image->getAt(image->shape() - 1);
    return std::make_shared<carta_volume::CasacoreImage>(name, std::move(image));
}

// Opens `path` (a CASA image folder, a MIRIAD folder or a FITS file) as CARTA's loaders do:
// `hdu` is OPEN_FILE's ("" or "0": the first; "1", or CARTA's "1: EXTNAME", another HDU of a
// FITS file). Throws with the reason when it cannot be read as a float image of 2 to 4 axes.
inline std::shared_ptr<carta_volume::CasacoreImage> OpenFile(const std::string& path, const std::string& name, const std::string& hdu) {
    unsigned int hdu_number = 0;
    if (!hdu.empty()) {
        auto [end, error] = std::from_chars(hdu.data(), hdu.data() + hdu.size(), hdu_number);
        if (error != std::errc() || (end != hdu.data() + hdu.size() && *end != ':')) {
            throw std::runtime_error("HDU \"" + hdu + "\" is not an HDU number");
        }
    }
    if (hdu_number != 0) {
        if (casacore::ImageOpener::imageType(path) != casacore::ImageOpener::FITS) {
            throw std::runtime_error("HDU " + std::to_string(hdu_number) + ": only a FITS file has HDUs");
        }
        return Served(std::make_shared<casacore::FITSImage>(path, 0, hdu_number), name);
    }
    std::unique_ptr<casacore::LatticeBase> lattice(casacore::ImageOpener::openImage(path));
    if (!lattice) {
        throw std::runtime_error("casacore cannot open it as an image");
    }
    if (lattice->dataType() != casacore::TpFloat) {
        throw std::runtime_error("not a float image (casacore data type " + std::to_string(lattice->dataType()) + ")");
    }
    std::shared_ptr<Image> image(dynamic_cast<Image*>(lattice.get()));
    if (!image) {
        throw std::runtime_error("casacore opened it as a lattice, not an image");
    }
    lattice.release();
    return Served(std::move(image), name);
}

// An image expression (casacore's LEL, OPEN_FILE's lel_expr) over images in `directory`,
// e.g. "2 * cube.image" or "a.image - b.image", named by its text. `allowed(path)` is the
// host's rule for every image it reads (CARTA's: inside the top-level folder): names are
// taken plain, relative to `directory` (a plain LEL name holds no '/'), and quoted or escaped
// names, which could name any path, are refused before casacore opens anything; the names
// casacore read are checked after.
inline std::shared_ptr<carta_volume::CasacoreImage> OpenExpression(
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
    return Served(
        std::make_shared<casacore::ImageExpr<casacore::Float>>(casacore::LatticeExpr<casacore::Float>(node), expression), expression);
}

} // namespace example

#endif // CARTA_VOLUME_EXAMPLES_CASACORE_IMAGE_H_
