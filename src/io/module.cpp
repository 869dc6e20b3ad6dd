#include "module.hpp"

#include <dlfcn.h>

#include <filesystem>
#include <map>
#include <mutex>

#include "mipcast/error.hpp"

namespace mipcast {

const ModuleHeader& module_entry(const std::string& name, const std::string& what) {
  static std::mutex mutex;
  static std::map<std::string, const ModuleHeader*> loaded;
  const std::lock_guard lock(mutex);
  if (const auto it = loaded.find(name); it != loaded.end()) return *it->second;
  Dl_info self{};
  if (!dladdr(reinterpret_cast<const void*>(&module_entry), &self) || !self.dli_fname)
    throw Error(what + ": cannot locate libmipcast_io to load its module " + name);
  const std::string file =
      (std::filesystem::path(self.dli_fname).parent_path() / ("libmipcast_" + name + ".so")).string();
  // Kept loaded for the life of the process: its code may be running in other threads.
  void* handle = dlopen(file.c_str(), RTLD_NOW | RTLD_LOCAL);
  if (!handle) {
    const char* message = dlerror();
    std::string e = message ? message : "";
    if (e.rfind(file + ": ", 0) == 0) e.erase(0, file.size() + 2);  // dlerror names the file too
    throw Error(what + ": cannot load " + file + ": " + (e.empty() ? "unknown error" : e));
  }
  using Entry = const ModuleHeader* (*)();
  const auto entry = reinterpret_cast<Entry>(dlsym(handle, ("mipcast_module_" + name).c_str()));
  const ModuleHeader* header = entry ? entry() : nullptr;
  if (!header) throw Error(what + ": " + file + " is not a mipcast module");
  if (std::string(header->version) != MIPCAST_VERSION)
    throw Error(what + ": " + file + " is of mipcast " + header->version + ", not " + MIPCAST_VERSION);
  loaded.emplace(name, header);
  return *header;
}

}  // namespace mipcast
