# server/: the supervisor's libraries and the cellvisord and cellctl programs.
foreach(part petri cell plugin_host devhost supervisor bus api journal app cellctl)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${part}/CMakeLists.txt)
    add_subdirectory(${part})
  endif()
endforeach()
