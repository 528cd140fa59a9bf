//! A classic CAN 2.0A data frame, independent of any Linux socket.
//!
//! Implements [`embedded_can::Frame`] so the codec, the simulator and every transport share one
//! frame type; the SocketCAN transport converts at its edge.

use embedded_can::{Id, StandardId};

/// An 11-bit-id data frame with up to 8 bytes (CANSimple uses nothing else; RTR is not used
/// because socketcand cannot carry it).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CanFrame {
    id: u16,
    len: u8,
    data: [u8; 8],
}

impl CanFrame {
    /// A frame with an 11-bit id; `None` if the id exceeds 0x7FF or the data exceeds 8 bytes.
    pub fn from_raw(id: u16, data: &[u8]) -> Option<CanFrame> {
        if id > 0x7FF || data.len() > 8 {
            return None;
        }
        let mut buf = [0u8; 8];
        buf[..data.len()].copy_from_slice(data);
        Some(CanFrame {
            id,
            len: data.len() as u8,
            data: buf,
        })
    }

    /// The 11-bit identifier.
    pub fn raw_id(&self) -> u16 {
        self.id
    }

    /// The payload.
    pub fn payload(&self) -> &[u8] {
        &self.data[..self.len as usize]
    }

    /// Worst-case length on the wire in bits, with stuff bits (CAN 2.0A data frame):
    /// 34 + 8n bits are subject to stuffing (at most one stuff bit per 4 after the first),
    /// plus 13 fixed bits (CRC delimiter, ACK, EOF) and 3 bits of interframe space.
    pub fn worst_case_bits(len: usize) -> u32 {
        let stuffed = 34 + 8 * len as u32;
        stuffed + (stuffed - 1) / 4 + 13 + 3
    }
}

impl embedded_can::Frame for CanFrame {
    fn new(id: impl Into<Id>, data: &[u8]) -> Option<Self> {
        match id.into() {
            Id::Standard(s) => CanFrame::from_raw(s.as_raw(), data),
            Id::Extended(_) => None,
        }
    }

    fn new_remote(_id: impl Into<Id>, _dlc: usize) -> Option<Self> {
        None
    }

    fn is_extended(&self) -> bool {
        false
    }

    fn is_remote_frame(&self) -> bool {
        false
    }

    fn id(&self) -> Id {
        // `id` is ≤ 0x7FF by construction.
        Id::Standard(StandardId::new(self.id).unwrap_or(StandardId::ZERO))
    }

    fn dlc(&self) -> usize {
        self.len as usize
    }

    fn data(&self) -> &[u8] {
        self.payload()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use embedded_can::Frame;

    #[test]
    fn limits() {
        assert!(CanFrame::from_raw(0x800, &[]).is_none());
        assert!(CanFrame::from_raw(1, &[0; 9]).is_none());
        let f = CanFrame::from_raw(0x7FF, &[1, 2, 3]).unwrap();
        assert_eq!(f.dlc(), 3);
        assert_eq!(f.data(), &[1, 2, 3]);
        assert_eq!(f.id(), Id::Standard(StandardId::new(0x7FF).unwrap()));
    }

    #[test]
    fn worst_case_length() {
        // 8-byte frame: 98 stuffable bits → 24 stuff bits, + 16 → 138 bits.
        assert_eq!(CanFrame::worst_case_bits(8), 98 + 24 + 16);
        assert_eq!(CanFrame::worst_case_bits(0), 34 + 8 + 16);
    }
}
