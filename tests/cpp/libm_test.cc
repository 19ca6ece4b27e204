// SPDX-License-Identifier: GPL-3.0-or-later
// A host that calls libm itself and links the plugin: its sqrt, fmod, round, cbrt and fma must
// bind to the system libm, never to the copies Rust's compiler-builtins carries inside the
// plugin archive (which must be hidden). Each function's address is taken through a volatile
// pointer, so the compiler cannot fold the call into an instruction, and dladdr says which
// object defines it.

#include <dlfcn.h>
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <string>

#include "carta_volume/plugin.h"

namespace {

std::string DefiningObject(void* address) {
    Dl_info info{};
    if (dladdr(address, &info) == 0 || info.dli_fname == nullptr) {
        return "(unknown)";
    }
    return info.dli_fname;
}

template <typename Function>
void ExpectFromLibm(const char* name, Function function) {
    volatile Function pointer = function;
    std::string object = DefiningObject(reinterpret_cast<void*>(pointer));
    EXPECT_NE(object.find("libm.so"), std::string::npos) << name << " resolves to " << object;
}

} // namespace

TEST(LibmTest, MathCallsOfTheHostBindToTheSystemLibm) {
    // Uses the plugin, so that the linker takes its archive in.
    EXPECT_FALSE(std::string(carta_volume::Version()).empty());
    ExpectFromLibm("sqrt", static_cast<double (*)(double)>(&::sqrt));
    ExpectFromLibm("fmod", static_cast<double (*)(double, double)>(&::fmod));
    ExpectFromLibm("round", static_cast<double (*)(double)>(&::round));
    ExpectFromLibm("cbrt", static_cast<double (*)(double)>(&::cbrt));
    ExpectFromLibm("fma", static_cast<double (*)(double, double, double)>(&::fma));
    ExpectFromLibm("floor", static_cast<double (*)(double)>(&::floor));
    volatile double value = 2.0;
    EXPECT_DOUBLE_EQ(std::sqrt(value) * std::sqrt(value), 2.0000000000000004);
}
