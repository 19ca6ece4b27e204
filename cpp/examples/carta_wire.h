// SPDX-License-Identifier: GPL-3.0-or-later
// The few CARTA ICD messages the CARTA-shaped host speaks, in CARTA's binary form: an 8-byte
// little-endian header {u16 event type, u16 ICD version, u32 request id} and a protobuf body
// with carta-protobuf's field numbers. CARTA generates these from its .proto files; a test host
// needs four messages, so they are read and written here by hand.

#ifndef CARTA_VOLUME_EXAMPLES_CARTA_WIRE_H_
#define CARTA_VOLUME_EXAMPLES_CARTA_WIRE_H_

#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

namespace carta_wire {

// CARTA's EventType enum (shared/enums.proto).
constexpr uint16_t kRegisterViewer = 1;
constexpr uint16_t kOpenFile = 4;
constexpr uint16_t kCloseFile = 13;
constexpr uint16_t kRegisterViewerAck = 18;
constexpr uint16_t kOpenFileAck = 21;
constexpr uint16_t kRegionHistogramData = 23;
constexpr uint16_t kIcdVersion = 28;

struct EventHeader {
    uint16_t type;
    uint16_t icd_version;
    uint32_t request_id;
};

inline bool ReadHeader(std::string_view message, EventHeader& head) {
    if (message.size() < sizeof(EventHeader)) {
        return false;
    }
    std::memcpy(&head, message.data(), sizeof(head));
    return true;
}

inline std::string Frame(uint16_t type, uint32_t request_id, const std::string& body) {
    EventHeader head{type, kIcdVersion, request_id};
    std::string frame(reinterpret_cast<const char*>(&head), sizeof(head));
    return frame + body;
}

// control/open_file.proto: OpenFile {directory 1, file 2, hdu 3 (strings), file_id 4
// (sfixed32), render_mode 5 (enum), lel_expr 6, support_aips_beam 7 (bools)}.
struct OpenFile {
    std::string directory, file, hdu;
    int32_t file_id = 0;
    bool lel_expr = false;
};

namespace detail {

inline bool Varint(std::string_view& in, uint64_t& value) {
    value = 0;
    for (int shift = 0; shift < 64 && !in.empty(); shift += 7) {
        auto byte = static_cast<uint8_t>(in.front());
        in.remove_prefix(1);
        value |= uint64_t(byte & 0x7f) << shift;
        if (!(byte & 0x80)) {
            return true;
        }
    }
    return false;
}

inline void PutVarint(std::string& out, uint64_t value) {
    while (value >= 0x80) {
        out.push_back(static_cast<char>((value & 0x7f) | 0x80));
        value >>= 7;
    }
    out.push_back(static_cast<char>(value));
}

// Calls field(number, wire_type, varint, bytes) for each field; false on a malformed body.
template <typename Field>
bool ForEachField(std::string_view in, Field&& field) {
    while (!in.empty()) {
        uint64_t key, varint = 0;
        std::string_view bytes;
        if (!Varint(in, key)) {
            return false;
        }
        switch (key & 7) {
            case 0:
                if (!Varint(in, varint)) {
                    return false;
                }
                break;
            case 1:
            case 5: {
                size_t size = (key & 7) == 1 ? 8 : 4;
                if (in.size() < size) {
                    return false;
                }
                bytes = in.substr(0, size);
                in.remove_prefix(size);
                break;
            }
            case 2: {
                uint64_t length;
                if (!Varint(in, length) || length > in.size()) {
                    return false;
                }
                bytes = in.substr(0, length);
                in.remove_prefix(length);
                break;
            }
            default:
                return false;
        }
        field(key >> 3, key & 7, varint, bytes);
    }
    return true;
}

inline int32_t Fixed32(std::string_view bytes) {
    int32_t value = 0;
    if (bytes.size() == 4) {
        std::memcpy(&value, bytes.data(), 4); // little-endian, as the host is
    }
    return value;
}

} // namespace detail

inline bool Decode(std::string_view body, OpenFile& message) {
    return detail::ForEachField(body, [&](uint64_t number, uint64_t wire, uint64_t varint, std::string_view bytes) {
        if (number == 1 && wire == 2) {
            message.directory = bytes;
        } else if (number == 2 && wire == 2) {
            message.file = bytes;
        } else if (number == 3 && wire == 2) {
            message.hdu = bytes;
        } else if (number == 4 && wire == 5) {
            message.file_id = detail::Fixed32(bytes);
        } else if (number == 6 && wire == 0) {
            message.lel_expr = varint != 0;
        }
    });
}

// control/close_file.proto: CloseFile {file_id 1 (sfixed32)}.
inline bool DecodeCloseFile(std::string_view body, int32_t& file_id) {
    file_id = 0;
    return detail::ForEachField(body, [&](uint64_t number, uint64_t wire, uint64_t, std::string_view bytes) {
        if (number == 1 && wire == 5) {
            file_id = detail::Fixed32(bytes);
        }
    });
}

// What OPEN_FILE_ACK says of an image opened: shared/defs.proto's FileInfo {name 1, type 2
// (FileType: CASA 0, FITS 3, HDF5 4)} and FileInfoExtended {dimensions 1, width 2, height 3,
// depth 4, stokes 5 (sfixed32), header_entries 7 (HeaderEntry {name 1, value 2, entry_type 3
// (STRING 0, FLOAT 1, INT 2), numeric_value 4 (double)})}: what CARTA's frontend makes its
// frame from (its size, and its WCS from the header).
struct FileDescription {
    std::string name;
    int32_t type = 3;
    int32_t width = 1, height = 1, depth = 1, stokes = 1;
    std::vector<std::pair<std::string, std::string>> header;
};

namespace detail {

inline void PutLengthDelimited(std::string& out, uint32_t field, const std::string& bytes) {
    out.push_back(static_cast<char>((field << 3) | 2));
    PutVarint(out, bytes.size());
    out += bytes;
}

inline void PutFixed32(std::string& out, uint32_t field, int32_t value) {
    out.push_back(static_cast<char>((field << 3) | 5));
    char bytes[4];
    std::memcpy(bytes, &value, 4);
    out.append(bytes, 4);
}

// One header card as CARTA's backend lists it: a string's quotes dropped, numbers also as
// numbers.
inline std::string HeaderEntry(const std::string& name, std::string value) {
    std::string entry;
    PutLengthDelimited(entry, 1, name);
    bool quoted = value.size() >= 2 && value.front() == '\'' && value.back() == '\'';
    if (quoted) {
        value = value.substr(1, value.size() - 2);
        while (!value.empty() && value.back() == ' ') {
            value.pop_back();
        }
    }
    PutLengthDelimited(entry, 2, value);
    char* end = nullptr;
    double number = quoted || value.empty() ? 0.0 : std::strtod(value.c_str(), &end);
    if (!quoted && end && *end == '\0') {
        bool integer = value.find_first_of(".eEdD") == std::string::npos;
        entry.push_back(0x18);
        entry.push_back(integer ? 2 : 1);
        entry.push_back(0x21);
        char bytes[8];
        std::memcpy(bytes, &number, 8);
        entry.append(bytes, 8);
    }
    return entry;
}

} // namespace detail

// OpenFileAck {success 1 (bool), file_id 2 (sfixed32), message 3 (string), file_info 4,
// file_info_extended 5}: whether the file opened (and why not) and, when it did and `file` is
// given, what CARTA's frontend needs to show it.
inline std::string OpenFileAck(bool success, int32_t file_id, const std::string& message, const FileDescription* file = nullptr) {
    std::string body;
    body.push_back(0x08);
    body.push_back(success ? 1 : 0);
    detail::PutFixed32(body, 2, file_id);
    if (!message.empty()) {
        detail::PutLengthDelimited(body, 3, message);
    }
    if (success && file) {
        std::string info;
        detail::PutLengthDelimited(info, 1, file->name);
        info.push_back(0x10);
        info.push_back(static_cast<char>(file->type));
        detail::PutLengthDelimited(body, 4, info);
        std::string extended;
        detail::PutFixed32(extended, 1, file->stokes > 1 ? 4 : (file->depth > 1 ? 3 : 2));
        detail::PutFixed32(extended, 2, file->width);
        detail::PutFixed32(extended, 3, file->height);
        detail::PutFixed32(extended, 4, file->depth);
        detail::PutFixed32(extended, 5, file->stokes);
        for (const auto& [name, value] : file->header) {
            detail::PutLengthDelimited(extended, 7, detail::HeaderEntry(name, value));
        }
        detail::PutLengthDelimited(body, 5, extended);
    }
    return body;
}

// stream/region_histogram.proto: RegionHistogramData {file_id 1, region_id 2, channel 3,
// stokes 4 (sfixed32), histograms 5, progress 6 (float), …}: what CARTA sends unasked after
// every OPEN_FILE_ACK that succeeded (the image's histogram, region -1), so that a client on
// the same socket meets frames that are neither its replies nor the plugin's.
inline std::string RegionHistogramData(int32_t file_id) {
    std::string body;
    auto fixed32 = [&](char key, const void* value) {
        body.push_back(key);
        body.append(static_cast<const char*>(value), 4);
    };
    const int32_t image_region = -1, first = 0;
    const float done = 1.0f;
    fixed32(0x0d, &file_id);
    fixed32(0x15, &image_region);
    fixed32(0x1d, &first);
    fixed32(0x25, &first);
    fixed32(0x35, &done);
    return body;
}

} // namespace carta_wire

#endif // CARTA_VOLUME_EXAMPLES_CARTA_WIRE_H_
