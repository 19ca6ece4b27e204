# Turns the bridge's static library into one whose only global symbols are the plugin's C++ API
# (namespace carta_volume, cxx's rust:: runtime and the bridge's cxxbridge1$ shims). Everything
# else inside it (its own ZFP, the Rust standard library, every Rust crate) becomes local, so it
# can neither clash with nor interpose on a host's own libzfp or any other library.
#
# cmake -DINPUT=libcarta_volume_bridge.a -DOUTPUT=libcarta_volume_plugin.a -DLINKER=ld
#       -DOBJCOPY=objcopy -DNM=nm -DAR=ar -P HidePluginSymbols.cmake

foreach(variable INPUT OUTPUT LINKER OBJCOPY NM AR)
  if(NOT ${variable})
    message(FATAL_ERROR "HidePluginSymbols.cmake needs -D${variable}=")
  endif()
endforeach()

include("${CMAKE_CURRENT_LIST_DIR}/PluginApi.cmake")

get_filename_component(work "${OUTPUT}" DIRECTORY)
set(combined "${work}/carta_volume_plugin.combined.o")
set(hidden "${work}/carta_volume_plugin.o")
set(localize "${work}/carta_volume_plugin.localize.txt")

function(run)
  execute_process(COMMAND ${ARGN} RESULT_VARIABLE result ERROR_VARIABLE error OUTPUT_VARIABLE output)
  if(NOT result EQUAL 0)
    message(FATAL_ERROR "${ARGN}\nfailed: ${error}")
  endif()
  set(run_output "${output}" PARENT_SCOPE)
endfunction()

# One relocatable object: references between the library's members are resolved here, so that
# they survive the symbols becoming local.
run(${LINKER} -r --whole-archive "${INPUT}" -o "${combined}.tmp")
# Rust embeds LLVM bitcode beside the machine code; binutils' tools hand an object carrying it
# to the LLVM plugin, which rejects it. Nothing links it, so it goes.
run(${OBJCOPY} --remove-section=.llvmbc --remove-section=.llvmcmd "${combined}.tmp" "${combined}")
file(REMOVE "${combined}.tmp")

# Every global definition outside the API becomes local, weak ones included: Rust's
# compiler-builtins defines sqrt, fmod, round, floor, fma … and __divti3-style helpers as weak
# symbols, and left global they would bind the host's own calls (CARTA's sqrt in 14 objects)
# to the plugin's copies instead of libm. Only C++'s weak definitions stay as they are: inline
# functions, template instances and the EH personality references (DW.ref.*) live in COMDAT
# groups that the linker merges by name, and a local copy of one would make it discard the
# wrong group. They are C++-mangled (_Z…) or DW.ref.*; a weak C name is never one of them.
run(${NM} --defined-only --extern-only --format=posix "${combined}")
string(REPLACE "\n" ";" lines "${run_output}")
set(names "")
foreach(line IN LISTS lines)
  if(line MATCHES "^([^ ]+) ([A-Za-z]) ")
    set(name "${CMAKE_MATCH_1}")
    set(type "${CMAKE_MATCH_2}")
    carta_volume_is_api_symbol("${name}" api)
    carta_volume_is_cxx_comdat_symbol("${name}" "${type}" comdat)
    if(type MATCHES "^[TDBRGSWVui]$" AND NOT api AND NOT comdat)
      string(APPEND names "${name}\n")
    endif()
  endif()
endforeach()
file(WRITE "${localize}" "${names}")
run(${OBJCOPY} "--localize-symbols=${localize}" "${combined}" "${hidden}")
file(REMOVE "${OUTPUT}" "${combined}")
run(${AR} crs "${OUTPUT}" "${hidden}")
