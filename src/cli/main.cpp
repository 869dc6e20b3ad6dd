// The mipcast command: info, render, rotate, bench, demo.
#include "cli.hpp"

int main(int argc, char** argv) { return mipcast::cli::run_cli(argc, argv); }
