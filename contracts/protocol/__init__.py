"""The dmdbench instrument protocol (version 2): SCPI-99 / IEEE 488.2 messages, definite-length
blocks with nothing after them, errors on the queue (docs/protocol.md).

    spec      the commands, error codes and limits, as data (docs/protocol.md is the prose)
    framing   pure parsers and encoders: bytes -> Command / reply, never a crash on garbage
    samples   the FETC? payload: detector samples packed as columns
    error_queue  the SCPI error queue behind SYST:ERR? (instruments and console alike)
    client    ProtocolClient (timeouts, retries of idempotent queries) and DeviceTimeout
"""

from dmdbench.contracts.protocol.client import (
    DeviceTimeout,
    ProtocolClient,
    identity_kind,
    identity_line,
    parse_identity,
    protocol_version,
)
from dmdbench.contracts.protocol.framing import (
    Block,
    Command,
    CrcError,
    ErrorReply,
    Incomplete,
    Line,
    ProtocolError,
    Reply,
    encode_block,
    encode_command,
    encode_error,
    encode_line,
    parse_block,
    parse_command,
    parse_error,
    parse_message,
    parse_reply,
)
from dmdbench.contracts.protocol.samples import pack_samples, unpack_samples
from dmdbench.contracts.protocol.spec import (
    COMMANDS,
    ERRORS,
    KINDS,
    MAX_BLOCK_BYTES,
    MAX_FETCH_SAMPLES,
    MAX_LINE_BYTES,
    PROTOCOL_VERSION,
    CommandSpec,
    canonical,
    command_spec,
    commands_of,
)

__all__ = [
    "COMMANDS", "ERRORS", "KINDS", "MAX_BLOCK_BYTES", "MAX_FETCH_SAMPLES", "MAX_LINE_BYTES",
    "PROTOCOL_VERSION", "Block", "Command", "CommandSpec", "CrcError", "DeviceTimeout",
    "ErrorReply", "Incomplete", "Line", "ProtocolClient", "ProtocolError", "Reply", "canonical",
    "command_spec", "commands_of", "encode_block", "encode_command", "encode_error",
    "encode_line", "identity_kind", "identity_line", "pack_samples", "parse_block",
    "parse_command", "parse_error", "parse_identity", "parse_message", "parse_reply",
    "protocol_version", "unpack_samples",
]
