// mipcast_fuzz_seeds OUT_DIR: writes the fuzzers' seed corpora (one folder per target).
#include <exception>
#include <iostream>

#include "fuzz/seeds.hpp"

int main(int argc, char** argv) {
  if (argc != 2) {
    std::cerr << "usage: mipcast_fuzz_seeds OUT_DIR\n";
    return 2;
  }
  try {
    std::cout << mipcast::fuzz::write_seeds(argv[1]) << " seeds written to " << argv[1] << "\n";
  } catch (const std::exception& e) {
    std::cerr << "mipcast_fuzz_seeds: error: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
