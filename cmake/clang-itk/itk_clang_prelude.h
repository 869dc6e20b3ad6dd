// Debian's ITK headers were generated for g++ only and stop with "Unsupported compiler" under clang. The
// fuzz build (clang, libFuzzer) force-includes this file where ITK is used: ITK's compiler header is read
// once as if by g++ 12 (__clang__ hidden, the GNU version raised from clang's 4.2), so it takes its GNU
// branch with C++17 features on, all of which clang implements; its include guard keeps it from being read
// again.
#pragma push_macro("__clang__")
#pragma push_macro("__GNUC__")
#pragma push_macro("__GNUC_MINOR__")
#undef __clang__
#undef __GNUC__
#undef __GNUC_MINOR__
#define __GNUC__ 12
#define __GNUC_MINOR__ 2
#include <itk_compiler_detection.h>
#pragma pop_macro("__GNUC_MINOR__")
#pragma pop_macro("__GNUC__")
#pragma pop_macro("__clang__")
