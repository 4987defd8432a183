# Client programs: each uses the modules' public headers only.
add_executable(hbeam-eval hbeam_eval_main.cpp)
target_link_libraries(hbeam-eval PRIVATE hbeam::sim hbeam::options)
