//! Any bytes into the server's decoder: it must return Ok or an error, never panic, hang or
//! allocate without bound.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Err(e) = starvla_serve::protocol::decode_request(data) {
        // Error replies are built from every error; building one must not panic either.
        let reply = starvla_serve::protocol::error_reply(None, &e);
        let _ = starvla_serve::protocol::encode_value(&reply);
    }
});
