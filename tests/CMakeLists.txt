# Catch2 v2 (Debian's catch2). One executable per layer; every TEST_CASE becomes a ctest test.
# Test cases tagged [slow] get the ctest label "slow" and are left out of `tools/run.sh test`;
# `tools/run.sh test-slow` runs them.
find_package(Catch2 REQUIRED)
find_package(nlohmann_json 3 REQUIRED)  # the meta of the PyTorch fixtures (tests/fixture.h)
include(Catch)

add_library(dd_test_main STATIC test_main.cpp)
target_link_libraries(dd_test_main PUBLIC Catch2::Catch2 nlohmann_json::nlohmann_json)

function(dd_add_test_suite name)
  file(GLOB sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${name}/*.cpp)
  add_executable(test_${name} ${sources})
  target_link_libraries(test_${name} PRIVATE dd_test_main ${ARGN} dd_warnings)
  target_include_directories(test_${name} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  target_compile_definitions(test_${name} PRIVATE
    DD_FIXTURE_DIR="${CMAKE_CURRENT_SOURCE_DIR}/reference/fixtures"
    DD_TEST_DATA_DIR="${CMAKE_CURRENT_SOURCE_DIR}/data"
    DD_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  # "--warn NoTests": a ctest entry whose name no longer matches its test case fails instead of
  # passing with nothing run. (Test names must not hold '[' or ']': CMake's lists would merge the
  # entries that follow such a name into one that matches nothing, and a ';' splits one in two.)
  catch_discover_tests(test_${name} TEST_SPEC "~[slow]" TEST_PREFIX "${name}." EXTRA_ARGS --warn NoTests
    PROPERTIES LABELS "${name}")
  # The slow set only for suites that have one: discovering an empty set warns ("contains no
  # tests!") on every build. The sources are configure dependencies so that a newly tagged case
  # re-runs this scan.
  set(has_slow FALSE)
  foreach(source ${sources})
    set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${source})
    file(READ ${source} text)
    string(FIND "${text}" "[slow]" at)
    if(NOT at EQUAL -1)
      set(has_slow TRUE)
    endif()
  endforeach()
  if(has_slow)
    catch_discover_tests(test_${name} TEST_SPEC "[slow]" TEST_PREFIX "${name}.slow." EXTRA_ARGS --warn NoTests
      PROPERTIES LABELS "slow")
  endif()
endfunction()

dd_add_test_suite(core dd_core)
dd_add_test_suite(geometry dd_geometry)
dd_add_test_suite(nn dd_nn)
dd_add_test_suite(synth dd_synth)
dd_add_test_suite(data dd_data dd_synth)
dd_add_test_suite(dynamicdepth dd_dynamicdepth dd_synth)
# The ddepth program itself, run as a user runs it (tests/cli/test_cli.cpp).
dd_add_test_suite(cli dd_opencv ${DD_OPENCV_videoio} nlohmann_json::nlohmann_json)
add_dependencies(test_cli ddepth)
target_compile_definitions(test_cli PRIVATE DD_DDEPTH="$<TARGET_FILE:ddepth>")

# The equation table of docs/ names existing tests (tests/check_equations_table.cmake).
add_test(NAME docs.equation_table_names_existing_tests
  COMMAND ${CMAKE_COMMAND} -DSOURCE_DIR=${PROJECT_SOURCE_DIR} -P
    ${CMAKE_CURRENT_SOURCE_DIR}/check_equations_table.cmake)
set_tests_properties(docs.equation_table_names_existing_tests PROPERTIES LABELS docs)
