// SPDX-License-Identifier: GPL-3.0-or-later
// The few CARTA ICD messages the CARTA-shaped host speaks, in CARTA's binary form: an 8-byte
// little-endian header {u16 event type, u16 ICD version, u32 request id} and a protobuf body
// with carta-protobuf's field numbers. CARTA generates these from its .proto files; a test host
// needs four messages, so they are read and written here by hand.

#ifndef CARTA_VOLUME_EXAMPLES_CARTA_WIRE_H_
#define CARTA_VOLUME_EXAMPLES_CARTA_WIRE_H_

#include <cstdint>
#include <cstring>
#include <string>
#include <string_view>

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

// OpenFileAck {success 1 (bool), file_id 2 (sfixed32), message 3 (string), …}: the fields a
// client needs to know whether the file opened, and why not.
inline std::string OpenFileAck(bool success, int32_t file_id, const std::string& message) {
    std::string body;
    body.push_back(0x08);
    body.push_back(success ? 1 : 0);
    body.push_back(0x15);
    char id[4];
    std::memcpy(id, &file_id, 4);
    body.append(id, 4);
    if (!message.empty()) {
        body.push_back(0x1a);
        detail::PutVarint(body, message.size());
        body += message;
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
