// Numbers as text for the tables and logs people read.
#pragma once

#include <string>

namespace dd {

// `value` with exactly `digits` digits after the point, as printf's "%.*f": "0.207", "-0.0450".
std::string format_fixed(double value, int digits);

}  // namespace dd
