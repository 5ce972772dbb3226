# Fails if the static library LIB has an undefined reference to a symbol matching the regular
# expression SYMBOLS (alternatives separated by |); WHAT names them in the messages.
#   cmake -DLIB=libflatrack.a -DNM=nm -DWHAT=allocator "-DSYMBOLS=malloc|free" -P check_no_symbols.cmake
execute_process(COMMAND ${NM} --undefined-only ${LIB} OUTPUT_VARIABLE symbols RESULT_VARIABLE rc)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "nm failed on ${LIB}")
endif()
string(REGEX MATCHALL "[ \t](${SYMBOLS})(@[^\n]*)?\n" found "${symbols}")
if(found)
  message(FATAL_ERROR "${LIB} references the ${WHAT}: ${found}")
endif()
message(STATUS "${LIB}: no references to the ${WHAT}")
