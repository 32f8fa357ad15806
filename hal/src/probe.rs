//! Round-trip latency probe packets (echo request/response).
