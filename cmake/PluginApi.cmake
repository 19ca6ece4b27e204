# What the plugin archive exports: the one definition HidePluginSymbols.cmake keeps global and
# tests/cpp/CheckExports.cmake checks against. carta_volume::… (the API, mangled _ZN12carta_volume,
# const members _ZNK…, typeinfo and vtables _ZT…), cxx's rust::… runtime, and the bridge's
# cxxbridge1$ shims.

function(carta_volume_is_api_symbol name result)
  if(name MATCHES "^_ZN?[KRO]*(4rust|12carta_volume)" OR name MATCHES "^_ZT[IVST]N?K?(4rust|12carta_volume)"
     OR name MATCHES "cxxbridge1\\$")
    set(${result} TRUE PARENT_SCOPE)
  else()
    set(${result} FALSE PARENT_SCOPE)
  endif()
endfunction()

# C++'s weak definitions that must stay weak (COMDAT group members the linker merges by name):
# mangled names (_Z…) and the EH personality references DW.ref.*, and GNU unique objects (nm's
# `u`: the function-local statics of inline functions and templates, such as libstdc++'s
# std::make_shared tag that SZ3's compressor instantiates), which the linkers merge by name by
# design and objcopy cannot make local. Everything else weak is a C symbol (Rust's
# compiler-builtins: sqrt, fmod, __divti3 …) and is hidden like any other.
function(carta_volume_is_cxx_comdat_symbol name type result)
  if((type MATCHES "^[WV]$" AND (name MATCHES "^_Z" OR name MATCHES "^DW\\.ref\\."))
     OR (type STREQUAL "u" AND name MATCHES "^_Z"))
    set(${result} TRUE PARENT_SCOPE)
  else()
    set(${result} FALSE PARENT_SCOPE)
  endif()
endfunction()
