//! CDR with its 4-byte encapsulation header, as ROS 2 (XCDR1, `CDR_LE`/`CDR_BE`) puts messages on the wire and
//! into bags. Alignment counts from the end of the header.

use cdr_encoding::{from_bytes, to_vec};
use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::error::{Result, RosError};

/// Encapsulation of little-endian plain CDR: representation id 0x0001, options 0.
pub const CDR_LE_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];
/// Encapsulation of big-endian plain CDR: representation id 0x0000.
const CDR_BE_ID: [u8; 2] = [0x00, 0x00];
/// Little-endian representation id.
const CDR_LE_ID: [u8; 2] = [0x00, 0x01];
/// Bytes of the encapsulation header.
const HEADER_LEN: usize = 4;

/// Encodes `value` as little-endian CDR after the encapsulation header.
pub fn encode<T: Serialize>(value: &T, type_name: &'static str) -> Result<Vec<u8>> {
    let body = to_vec::<T, byteorder::LittleEndian>(value)
        .map_err(|e| RosError::Cdr { type_name, reason: format!("cannot encode: {e}") })?;
    let mut bytes = Vec::with_capacity(HEADER_LEN + body.len());
    bytes.extend_from_slice(&CDR_LE_HEADER);
    bytes.extend_from_slice(&body);
    Ok(bytes)
}

/// Decodes CDR bytes with their encapsulation header, little or big endian.
pub fn decode<T: DeserializeOwned>(bytes: &[u8], type_name: &'static str) -> Result<T> {
    let cdr_err = |reason: String| RosError::Cdr { type_name, reason };
    let (header, body) = bytes
        .split_at_checked(HEADER_LEN)
        .ok_or_else(|| cdr_err(format!("{} bytes: shorter than the encapsulation header", bytes.len())))?;
    let decoded = match [header[0], header[1]] {
        CDR_LE_ID => from_bytes::<T, byteorder::LittleEndian>(body),
        CDR_BE_ID => from_bytes::<T, byteorder::BigEndian>(body),
        other => {
            return Err(cdr_err(format!(
                "encapsulation {other:02x?}: only plain CDR (00 00 big endian, 00 01 little endian) is supported"
            )));
        }
    };
    let (value, _consumed) = decoded.map_err(|e| cdr_err(format!("malformed CDR ({} bytes): {e}", bytes.len())))?;
    Ok(value)
}
