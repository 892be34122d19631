// The fuzz build compiles tinyobjloader from its header, instrumented like our code, instead of
// linking Debian's prebuilt library: the fuzzer then sees (and ASan checks) inside the OBJ parser.
#define TINYOBJLOADER_IMPLEMENTATION
#include <tiny_obj_loader.h>
