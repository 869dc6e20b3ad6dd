#pragma once
// Loading volumes and writing images: the file side of mipcast.
#include "mipcast/convert.hpp"
#include "mipcast/encode.hpp"
#include "mipcast/error.hpp"
#include "mipcast/load.hpp"
#include "mipcast/window.hpp"
