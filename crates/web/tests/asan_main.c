/* SPDX-License-Identifier: GPL-3.0-or-later */
/* The browser's decoder (wasm/decode.c with libzfp), built natively under AddressSanitizer and
 * UndefinedBehaviorSanitizer: WebAssembly's bounds checks only stop reads outside the whole
 * linear memory, so this is where a read past a payload or an output buffer would show.
 * Arguments: pairs of PAYLOAD EXPECTED, EXPECTED being the Rust decoder's voxels (.f32) or "-"
 * for a payload it refuses. Every buffer is allocated to its exact size. */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

int32_t cvol_payload_voxels(const uint8_t* bytes, uint32_t length);
int32_t cvol_decode(const uint8_t* bytes, uint32_t length, float* values, uint32_t capacity);
const char* cvol_error_message(void);

static uint8_t* read_file(const char* path, long* length) {
    FILE* file = fopen(path, "rb");
    if (!file)
        return NULL;
    fseek(file, 0, SEEK_END);
    *length = ftell(file);
    fseek(file, 0, SEEK_SET);
    uint8_t* bytes = malloc(*length > 0 ? (size_t)*length : 1);
    if (*length > 0 && fread(bytes, 1, (size_t)*length, file) != (size_t)*length)
        *length = -1;
    fclose(file);
    return bytes;
}

int main(int argc, char** argv) {
    int failures = 0;
    for (int i = 1; i + 1 < argc; i += 2) {
        long length = 0, expected_length = 0;
        uint8_t* payload = read_file(argv[i], &length);
        if (!payload || length < 0) {
            fprintf(stderr, "%s: unreadable\n", argv[i]);
            return 2;
        }
        /* An exact copy, so that a read one byte past the payload is caught. */
        uint8_t* exact = malloc(length > 0 ? (size_t)length : 1);
        memcpy(exact, payload, (size_t)length);
        int32_t voxels = cvol_payload_voxels(exact, (uint32_t)length);
        int32_t status = voxels;
        float* values = NULL;
        if (voxels > 0) {
            values = malloc((size_t)voxels * sizeof(float));
            status = cvol_decode(exact, (uint32_t)length, values, (uint32_t)voxels);
        }
        if (strcmp(argv[i + 1], "-") == 0) {
            if (status >= 0) {
                fprintf(stderr, "%s: accepted, the Rust decoder refuses it\n", argv[i]);
                failures++;
            }
        } else {
            uint8_t* expected = read_file(argv[i + 1], &expected_length);
            if (status < 0) {
                fprintf(stderr, "%s: refused (%s), the Rust decoder accepts it\n", argv[i], cvol_error_message());
                failures++;
            } else if (expected_length != (long)voxels * 4 || memcmp(expected, values, (size_t)expected_length) != 0) {
                fprintf(stderr, "%s: voxels differ from the Rust decoder's\n", argv[i]);
                failures++;
            }
            free(expected);
        }
        free(values);
        free(exact);
        free(payload);
    }
    printf("%d payloads, %d failures\n", (argc - 1) / 2, failures);
    return failures == 0 ? 0 : 1;
}
