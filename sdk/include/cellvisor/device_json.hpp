// The device contract's values as JSON, every member of each, for whatever carries them out of
// the process (the device host's DDS messages, the API). One list of members per type: a member
// added to a type in device.hpp is added here, and every carrier follows. Reading fills an
// absent member with its default, so an older peer's message still reads.
#pragma once

#include <cellvisor/device.hpp>

namespace cellvisor {

NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(InstructionSpec, name, description, args_schema)
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(EventSpec, name, description)
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(DeviceDescription, type, instructions, events,
                                                model)
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(Instruction, id, name, args)
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(Outcome, ok, result, code, message)

NLOHMANN_JSON_SERIALIZE_ENUM(QueriedOutcome::Kind, {{QueriedOutcome::Kind::unknown, "unknown"},
                                                    {QueriedOutcome::Kind::done, "done"},
                                                    {QueriedOutcome::Kind::failed, "failed"},
                                                    {QueriedOutcome::Kind::not_started,
                                                     "not_started"}})
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(QueriedOutcome, kind, result, code, message)

}  // namespace cellvisor
