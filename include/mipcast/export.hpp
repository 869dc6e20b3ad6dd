#pragma once
// Symbol visibility. mipcast's libraries and modules are built with hidden symbols (-fvisibility=hidden); a header
// exports what it declares between MIPCAST_API_BEGIN and MIPCAST_API_END (the public headers: the API) or between
// MIPCAST_INTERNAL_BEGIN and MIPCAST_INTERNAL_END (internal headers whose units the project's own libraries, modules,
// tests and benchmarks share: not part of the API). MIPCAST_API exports one declaration (a module's entry point).
#define MIPCAST_API __attribute__((visibility("default")))
#define MIPCAST_API_BEGIN _Pragma("GCC visibility push(default)")
#define MIPCAST_API_END _Pragma("GCC visibility pop")
#define MIPCAST_INTERNAL_BEGIN MIPCAST_API_BEGIN
#define MIPCAST_INTERNAL_END MIPCAST_API_END
