// SPDX-License-Identifier: GPL-3.0-or-later
// How carta-shaped-host opens an IDIA HDF5 file (what CARTA's Hdf5Loader reads, fits2idia's
// layout): /0/DATA through libhdf5, its header from /0's attributes, the first Stokes plane of a
// 4-D cube. CARTA itself wraps such a file as a casacore image of its own (CartaHdf5Image) and
// hands it to the plugin through carta_volume::CasacoreImage like every other format; this test
// host has no such class, so it reads the file as a carta_volume::HostImage directly.

#ifndef CARTA_VOLUME_EXAMPLES_HDF5_IMAGE_H_
#define CARTA_VOLUME_EXAMPLES_HDF5_IMAGE_H_

#include <hdf5.h>

#include <cinttypes>
#include <cstdio>
#include <mutex>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "carta_volume/plugin.h"

namespace example {

class Hdf5Image : public carta_volume::HostImage {
public:
    Hdf5Image(const std::string& path, std::string name) : _name(std::move(name)) {
        _file = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
        if (_file < 0) {
            throw std::runtime_error("libhdf5 cannot open it");
        }
        _data = H5Dopen2(_file, "0/DATA", H5P_DEFAULT);
        if (_data < 0) {
            Close();
            throw std::runtime_error("no /0/DATA: not an IDIA HDF5 file");
        }
        hid_t space = H5Dget_space(_data);
        int rank = H5Sget_simple_extent_ndims(space);
        if (rank >= 2 && rank <= 4) {
            _dims.resize(rank);
            H5Sget_simple_extent_dims(space, _dims.data(), nullptr);
        }
        H5Sclose(space);
        if (_dims.empty()) {
            Close();
            throw std::runtime_error("/0/DATA has " + std::to_string(rank) + " axes; this host reads 2 to 4");
        }
        ReadHeader();
    }

    ~Hdf5Image() override {
        Close();
    }

    rust::String Name() const override {
        return _name;
    }

    // HDF5 dims are slowest first: (stokes, z, y, x).
    carta_volume::ImageShape Shape() const override {
        size_t n = _dims.size();
        return {_dims[n - 1], _dims[n - 2], n >= 3 ? _dims[n - 3] : 1};
    }

    rust::Vec<carta_volume::HeaderEntry> Header() const override {
        rust::Vec<carta_volume::HeaderEntry> header;
        for (const auto& [key, value] : _header) {
            header.push_back({key, value});
        }
        return header;
    }

    void Read(const carta_volume::ImageRegion& region, rust::Slice<float> out) const override {
        const size_t n = _dims.size();
        std::vector<hsize_t> start(n, 0), count(n, 1);
        start[n - 1] = region.x0;
        count[n - 1] = region.x1 - region.x0;
        start[n - 2] = region.y0;
        count[n - 2] = region.y1 - region.y0;
        if (n >= 3) {
            start[n - 3] = region.z0;
            count[n - 3] = region.z1 - region.z0;
        }
        hsize_t voxels = 1;
        for (hsize_t c : count) {
            voxels *= c;
        }
        if (voxels != out.size()) {
            throw std::logic_error("the region's voxels and the buffer's length differ");
        }
        std::lock_guard<std::mutex> lock(_mutex);
        hid_t file_space = H5Dget_space(_data);
        H5Sselect_hyperslab(file_space, H5S_SELECT_SET, start.data(), nullptr, count.data(), nullptr);
        hid_t memory_space = H5Screate_simple(1, &voxels, nullptr);
        herr_t status = H5Dread(_data, H5T_NATIVE_FLOAT, memory_space, file_space, H5P_DEFAULT, out.data());
        H5Sclose(memory_space);
        H5Sclose(file_space);
        if (status < 0) {
            throw std::runtime_error("libhdf5 could not read /0/DATA");
        }
    }

private:
    void Close() {
        if (_data >= 0) {
            H5Dclose(_data);
        }
        if (_file >= 0) {
            H5Fclose(_file);
        }
        _data = _file = -1;
    }

    // Every scalar attribute of /0 as a FITS card writes its value: strings quoted, floats
    // with their digits, integers, logicals (fits2idia writes them as uint8) T or F.
    void ReadHeader() {
        hid_t group = H5Gopen2(_file, "0", H5P_DEFAULT);
        if (group < 0) {
            return;
        }
        hsize_t index = 0;
        H5Aiterate2(group, H5_INDEX_NAME, H5_ITER_NATIVE, &index, &Hdf5Image::OnAttribute, this);
        H5Gclose(group);
    }

    static herr_t OnAttribute(hid_t group, const char* name, const H5A_info_t* /*info*/, void* self) {
        auto* image = static_cast<Hdf5Image*>(self);
        hid_t attribute = H5Aopen(group, name, H5P_DEFAULT);
        hid_t type = H5Aget_type(attribute);
        std::string value;
        switch (H5Tget_class(type)) {
            case H5T_STRING: {
                std::string text;
                if (H5Tis_variable_str(type) > 0) {
                    char* variable = nullptr;
                    hid_t memory = H5Tget_native_type(type, H5T_DIR_ASCEND);
                    if (H5Aread(attribute, memory, &variable) >= 0 && variable) {
                        text = variable;
                        H5free_memory(variable);
                    }
                    H5Tclose(memory);
                } else {
                    std::vector<char> fixed(H5Tget_size(type) + 1, '\0');
                    if (H5Aread(attribute, type, fixed.data()) >= 0) {
                        text = fixed.data();
                    }
                }
                value = "'" + text + "'";
                break;
            }
            case H5T_FLOAT: {
                double number = 0;
                if (H5Aread(attribute, H5T_NATIVE_DOUBLE, &number) >= 0) {
                    char text[32];
                    std::snprintf(text, sizeof(text), "%.17G", number);
                    value = text;
                }
                break;
            }
            case H5T_INTEGER: {
                long long number = 0;
                if (H5Aread(attribute, H5T_NATIVE_LLONG, &number) >= 0) {
                    bool logical = H5Tget_size(type) == 1 && H5Tget_sign(type) == H5T_SGN_NONE;
                    value = logical ? (number ? "T" : "F") : std::to_string(number);
                }
                break;
            }
            default:
                break;
        }
        H5Tclose(type);
        H5Aclose(attribute);
        if (!value.empty()) {
            image->_header.emplace_back(name, value);
        }
        return 0;
    }

    std::string _name;
    hid_t _file = -1;
    hid_t _data = -1;
    std::vector<hsize_t> _dims;
    std::vector<std::pair<std::string, std::string>> _header;
    mutable std::mutex _mutex;
};

} // namespace example

#endif // CARTA_VOLUME_EXAMPLES_HDF5_IMAGE_H_
