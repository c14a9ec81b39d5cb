# The service and the command line, one CMake target per layer (docs/architecture.md has the table
# of what each may use; tests/layers checks every #include against it). Lower layers first.
find_package(nlohmann_json 3 REQUIRED)
foreach(layer obs store config codec transport app api cli)
  add_subdirectory(${layer})
endforeach()
