// The error codes of the control API: JSON-RPC 2.0's own, and cellvisor's application codes
// (documented in docs/api.md). Clients such as cellctl map them to exit codes.
#pragma once

namespace cellvisor::server::api::code {

inline constexpr int kParseError = -32700;
inline constexpr int kInvalidRequest = -32600;
inline constexpr int kMethodNotFound = -32601;
inline constexpr int kInvalidParams = -32602;
inline constexpr int kInternalError = -32603;

inline constexpr int kNotAuthenticated = -32001;  // the method needs a token: session.login first
inline constexpr int kForbidden = -32002;         // the connection's role is too low
inline constexpr int kLoginFailed = -32003;       // unknown token
inline constexpr int kServerBusy = -32004;        // connection limit reached (sent, then closed)
inline constexpr int kLineTooLong = -32005;       // request line over the limit (sent, then closed)
inline constexpr int kTooSlow = -32006;           // a line or the login not finished in time (sent, then closed)
inline constexpr int kInvalidState = -32010;      // command not valid in the cell's state
inline constexpr int kManualModeRequired = -32011;
inline constexpr int kUnknownDevice = -32012;
inline constexpr int kUnknownInstruction = -32013;
inline constexpr int kUnknownTransition = -32014;
inline constexpr int kNotEnabled = -32015;         // transition not enabled in the marking
inline constexpr int kDeviceUnavailable = -32016;  // device not active
inline constexpr int kInstructionFailed = -32017;  // the device reported failure
inline constexpr int kNotAvailable = -32020;       // feature not present in this server (journal)
inline constexpr int kInvalidCell = -32030;       // cell.reload: the edited cell is invalid (data.diagnostics)
inline constexpr int kReloadInProgress = -32031;  // cell.reload: another reload is still being checked

}  // namespace cellvisor::server::api::code
