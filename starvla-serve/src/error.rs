//! Errors of the server, its protocol and its client. Every message names the field, file or
//! limit at fault, because it travels back to a benchmark process whose author cannot read our logs.

/// Result with [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// What went wrong, by who must fix it.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The frame is not a msgpack document we can read (random bytes, truncated, too deep).
    #[error("malformed message: {0}")]
    Decode(String),
    /// The document is msgpack but not a valid request (missing key, wrong dtype or shape).
    #[error("invalid request: {0}")]
    Request(String),
    /// `unnorm_key` names no embodiment of the checkpoint's statistics.
    #[error("unknown unnorm_key `{name}`; this checkpoint has: {known}")]
    UnknownUnnormKey { name: String, known: String },
    /// The model (or its un-normalisation) failed on a well-formed request.
    #[error("model error: {0}")]
    Model(String),
    /// A limit of the server was reached (message size, queue, connections).
    #[error("{0}")]
    Limit(String),
    /// Loading the checkpoint or starting the server failed.
    #[error(transparent)]
    Core(#[from] starvla_core::Error),
    /// A socket or websocket failure.
    #[error("transport: {0}")]
    Transport(String),
    /// The server answered with an error reply (client side).
    #[error("server error: {0}")]
    Server(String),
}

impl Error {
    /// A short machine-readable kind, sent as `error.kind` beside the message.
    pub fn kind(&self) -> &'static str {
        match self {
            Error::Decode(_) => "malformed_message",
            Error::Request(_) => "invalid_request",
            Error::UnknownUnnormKey { .. } => "unknown_unnorm_key",
            Error::Model(_) => "model_error",
            Error::Limit(_) => "limit",
            Error::Core(_) => "server_error",
            Error::Transport(_) => "transport",
            Error::Server(_) => "server_error",
        }
    }
}

impl From<tokio_tungstenite::tungstenite::Error> for Error {
    fn from(e: tokio_tungstenite::tungstenite::Error) -> Self {
        Error::Transport(e.to_string())
    }
}
