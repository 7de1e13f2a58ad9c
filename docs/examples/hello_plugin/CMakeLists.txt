# A device plugin built outside the cellvisor tree, against an installed cellvisor:
#   cmake -S . -B build -DCMAKE_PREFIX_PATH=/opt/cellvisor && cmake --build build
#   cellvisord --plugin-path build hello_cell.json --autostart
cmake_minimum_required(VERSION 3.25)
project(hello_plugin LANGUAGES CXX)

find_package(cellvisor 0.1 REQUIRED)

# cellvisor_add_plugin() builds a MODULE library named cellvisor_<name>.so, linked to
# cellvisor::sdk, with default visibility so that the plugin shares Boost.Asio with cellvisord
# (docs/plugin-guide.md, "One Asio in the process").
cellvisor_add_plugin(hello hello.cpp)
