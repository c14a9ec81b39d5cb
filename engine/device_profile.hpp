#pragma once
// Device profiles: the stochastic model of a class of devices, by one name everywhere (the API's
// device_profile, the CLI's --profile): "paper-table1", the paper's instruments (Table 1) as they
// are, and "phone", a handheld smartphone seen through the phone adapter.
#include <string>

#include "engine/session.hpp"

namespace wikaf::engine {

enum class DeviceProfile {
  paper_table1,  ///< "paper-table1": the paper's instruments (Table 1) as they are
  phone,         ///< "phone": a handheld smartphone (see session_options_for)
};
/// The profile's name: "paper-table1" or "phone".
const char* to_string(DeviceProfile p);
/// A profile by its name; false with error if unknown.
bool parse_device_profile(const std::string& text, DeviceProfile& out, std::string& error);

/// Session options for a profile and motion model (origin and keep_history are the caller's).
SessionOptions session_options_for(DeviceProfile profile, MotionModelKind model);

}  // namespace wikaf::engine
