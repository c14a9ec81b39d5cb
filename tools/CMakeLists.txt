# Offline tools over recorded walks.
add_subdirectory(eval)
