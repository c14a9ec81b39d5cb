# wikaf_sim: offline tools over simulated walks: the simulator, scenario evaluation with the ideal
# causal filter it is measured against and the oracle prefilter, and the side-by-side replay of two
# rule bases. The engine alone; no server code.
add_library(wikaf_sim STATIC simulator.cpp evaluation.cpp ideal_filter.cpp rules_compare.cpp)
target_link_libraries(wikaf_sim PUBLIC wikaf_engine)
