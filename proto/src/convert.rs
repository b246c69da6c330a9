//! Conversions between the wire messages and Rust values.
//!
//! Always here: the packing of observations ([`pack_f32`], [`unpack_f32`]), which every client
//! needs. With the `sim` feature: the conversions between the messages and the simulation core's
//! types (scenario, spec, step results), which the server and the trainer use.

use bytes::Bytes;

#[cfg(feature = "sim")]
mod sim;
#[cfg(feature = "sim")]
pub use sim::*;

/// Packs float32 values little-endian, the wire layout of observations.
pub fn pack_f32(values: &[f32]) -> Bytes {
    let mut out = Vec::with_capacity(values.len() * 4);
    for v in values {
        out.extend_from_slice(&v.to_le_bytes());
    }
    Bytes::from(out)
}

/// Unpacks little-endian float32 values (a trailing partial value is ignored).
pub fn unpack_f32(bytes: &[u8]) -> Vec<f32> {
    bytes
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn f32_packing_round_trips() {
        let v = [0.0f32, -1.5, f32::MAX, 1e-30];
        assert_eq!(unpack_f32(&pack_f32(&v)), v);
    }
}
