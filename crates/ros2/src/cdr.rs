//! Messages in CDR as rosbag2 stores them: the 4-byte encapsulation header of plain
//! little-endian CDR (`00 01 00 00`), then the message, aligned from after the header
//! (through `cdr-encoding`, serde's CDR serialiser of RustDDS).

use byteorder::LittleEndian;

use crate::error::{Result, Ros2Error};
use crate::msg::Message;

/// The encapsulation header of plain CDR, little-endian.
pub const CDR_LE: [u8; 4] = [0, 1, 0, 0];

/// `message` in CDR, its encapsulation header first.
pub fn encode<M: Message>(message: &M) -> Result<Vec<u8>> {
    let body = cdr_encoding::to_vec::<M, LittleEndian>(message).map_err(|e| Ros2Error::Cdr {
        type_name: M::TYPE.into(),
        what: e.to_string(),
    })?;
    let mut out = Vec::with_capacity(4 + body.len());
    out.extend_from_slice(&CDR_LE);
    out.extend_from_slice(&body);
    Ok(out)
}

/// A message from its CDR (little-endian plain CDR only: the header says which).
pub fn decode<M: Message>(bytes: &[u8]) -> Result<M> {
    let bad = |what: String| Ros2Error::Cdr {
        type_name: M::TYPE.into(),
        what,
    };
    let (header, body) = bytes
        .split_first_chunk::<4>()
        .ok_or_else(|| bad(format!("{} bytes, no encapsulation header", bytes.len())))?;
    if header[..2] != CDR_LE[..2] {
        return Err(bad(format!(
            "encapsulation {:02x}{:02x}: only plain little-endian CDR (0001) is read",
            header[0], header[1]
        )));
    }
    let (message, _) =
        cdr_encoding::from_bytes::<M, LittleEndian>(body).map_err(|e| bad(e.to_string()))?;
    Ok(message)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::{Header, JointState, Time};

    /// A JointState's bytes, worked out by hand from the CDR rules: a string is its length
    /// with the NUL, then its bytes and the NUL; a sequence its length, then its elements,
    /// each aligned to its size from after the encapsulation header.
    #[test]
    fn a_joint_state_is_laid_out_as_cdr_says() {
        let m = JointState {
            header: Header {
                stamp: Time { sec: 3, nanosec: 7 },
                frame_id: "b".into(),
            },
            name: vec!["j1".into()],
            position: vec![1.5],
            velocity: vec![],
            effort: vec![-2.0],
        };
        let bytes = encode(&m).unwrap();
        let mut want = CDR_LE.to_vec();
        want.extend(3i32.to_le_bytes());
        want.extend(7u32.to_le_bytes());
        want.extend(2u32.to_le_bytes());
        want.extend(b"b\0\0\0"); // "b", NUL, padding to 4
        want.extend(1u32.to_le_bytes());
        want.extend(3u32.to_le_bytes());
        want.extend(b"j1\0\0"); // "j1", NUL, then padding to 4 for the next length
        want.extend(1u32.to_le_bytes());
        want.extend(1.5f64.to_le_bytes()); // at 32 from the header: aligned to 8 already
        want.extend(0u32.to_le_bytes());
        want.extend(1u32.to_le_bytes());
        want.extend((-2.0f64).to_le_bytes()); // at 48
        assert_eq!(bytes, want);
        assert_eq!(decode::<JointState>(&bytes).unwrap(), m);
    }

    /// A big-endian or truncated message is refused, naming the type.
    #[test]
    fn foreign_encapsulations_and_short_messages_are_refused() {
        let e = decode::<JointState>(&[0, 0, 0, 0, 1])
            .unwrap_err()
            .to_string();
        assert!(e.contains("JointState") && e.contains("0000"), "{e}");
        assert!(decode::<JointState>(&[0, 1]).is_err());
        assert!(decode::<JointState>(&[0, 1, 0, 0, 3]).is_err());
    }
}
