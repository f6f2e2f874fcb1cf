//! Any bytes into the server's decoder: it must return Ok or an error, never panic, hang or
//! allocate without bound; the fast msgpack reader must agree with rmpv's.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    // The fast msgpack reader builds exactly what rmpv builds (compared re-encoded: NaN-safe).
    match (starvla_serve::protocol::decode_value(data), starvla_serve::protocol::decode_value_rmpv(data)) {
        (Ok(a), Ok(b)) => assert_eq!(starvla_serve::protocol::encode_value(&a), starvla_serve::protocol::encode_value(&b)),
        (Err(_), Err(_)) => {}
        (a, b) => panic!("readers disagree: {a:?} vs {b:?}"),
    }
    if let Err(e) = starvla_serve::protocol::decode_request(data) {
        // Error replies are built from every error; building one must not panic either.
        let reply = starvla_serve::protocol::error_reply(None, &e);
        let _ = starvla_serve::protocol::encode_value(&reply);
    }
});
