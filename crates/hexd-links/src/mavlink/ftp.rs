//! MAVLink FTP (<https://mavlink.io/en/services/ftp.html>), read-only and with one file: the
//! parameter table as `@PARAM/param.pck`, ArduPilot's packed format, which MAVProxy (and
//! Mission Planner) download before falling back to PARAM_REQUEST_LIST. Answering it at once
//! gives a ground station every parameter in one round trip instead of waiting for an FTP
//! timeout. Pure: requests in, reply payloads out.
//!
//! Supported: OpenFileRO of `@PARAM/param.pck` (any `?query`, e.g. MAVProxy's
//! `withdefaults=1`: hexd sends the file without defaults, which the format allows), ReadFile,
//! BurstReadFile, TerminateSession, ResetSessions. Every other path is NAKed FileNotFound and
//! every other opcode UnknownCommand, so nothing waits for a timeout.

use hexd_control::control::api::ParamValue;

pub const OP_TERMINATE_SESSION: u8 = 1;
pub const OP_RESET_SESSIONS: u8 = 2;
pub const OP_LIST_DIRECTORY: u8 = 3;
pub const OP_OPEN_FILE_RO: u8 = 4;
pub const OP_READ_FILE: u8 = 5;
pub const OP_CALC_FILE_CRC32: u8 = 14;
pub const OP_BURST_READ_FILE: u8 = 15;
pub const OP_ACK: u8 = 128;
pub const OP_NAK: u8 = 129;
pub const ERR_INVALID_SESSION: u8 = 4;
pub const ERR_END_OF_FILE: u8 = 6;
pub const ERR_UNKNOWN_COMMAND: u8 = 7;
pub const ERR_FILE_NOT_FOUND: u8 = 10;

/// Header bytes before the data (seq u16, session, opcode, size, req_opcode, burst_complete,
/// padding, offset u32).
pub const HEADER_LEN: usize = 12;
/// Data bytes per FTP message.
pub const MAX_DATA: usize = 239;
/// The parameter file's path.
pub const PARAM_FILE: &str = "@PARAM/param.pck";

/// One FTP payload (FILE_TRANSFER_PROTOCOL `payload`).
pub type Payload = [u8; 251];

/// The request fields hexd reads.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Request {
    pub seq: u16,
    pub session: u8,
    pub opcode: u8,
    pub size: u8,
    pub offset: u32,
}

impl Request {
    pub fn parse(p: &Payload) -> Request {
        Request {
            seq: u16::from_le_bytes([p[0], p[1]]),
            session: p[2],
            opcode: p[3],
            size: p[4],
            offset: u32::from_le_bytes([p[8], p[9], p[10], p[11]]),
        }
    }
}

/// `@PARAM/param.pck`: magic 0x671b, count, count, then per parameter a type byte (4 = float),
/// a length byte ((name length − 1) << 4 | bytes shared with the previous name), the name's
/// new bytes and the little-endian f32. Names are at most 16 bytes, so the nibble holds them.
pub fn param_file(params: &[ParamValue]) -> Vec<u8> {
    let count = params.len().min(u16::MAX as usize) as u16;
    let mut out = Vec::with_capacity(6 + params.len() * 20);
    out.extend_from_slice(&0x671b_u16.to_le_bytes());
    out.extend_from_slice(&count.to_le_bytes());
    out.extend_from_slice(&count.to_le_bytes());
    let mut last: &[u8] = &[];
    for p in params.iter().take(count as usize) {
        let name = &p.name.as_bytes()[..p.name.len().min(16)];
        // Share at most 15 bytes and always send at least one new byte.
        let common = last
            .iter()
            .zip(name)
            .take_while(|(a, b)| a == b)
            .count()
            .min(15)
            .min(name.len().saturating_sub(1));
        let new = &name[common..];
        out.push(4);
        out.push((((new.len() - 1) as u8) << 4) | common as u8);
        out.extend_from_slice(new);
        out.extend_from_slice(&(p.value as f32).to_le_bytes());
        last = name;
    }
    out
}

/// The one open file (hexd serves one reader at a time; a new open replaces it).
#[derive(Debug, Default)]
pub struct Server {
    open: Option<(u8, Vec<u8>)>,
}

fn reply(
    req: &Request,
    k: u16,
    opcode: u8,
    offset: u32,
    data: &[u8],
    burst_complete: bool,
) -> Payload {
    let mut p = [0u8; 251];
    p[0..2].copy_from_slice(&req.seq.wrapping_add(1 + k).to_le_bytes());
    p[2] = req.session;
    p[3] = opcode;
    p[4] = data.len() as u8;
    p[5] = req.opcode;
    p[6] = burst_complete as u8;
    p[8..12].copy_from_slice(&offset.to_le_bytes());
    p[HEADER_LEN..HEADER_LEN + data.len()].copy_from_slice(data);
    p
}

fn nak(req: &Request, err: u8) -> Payload {
    reply(req, 0, OP_NAK, req.offset, &[err], false)
}

impl Server {
    /// Answer one request; `params` is the table now (read when the file is opened).
    pub fn handle(&mut self, payload: &Payload, params: &[ParamValue]) -> Vec<Payload> {
        let req = Request::parse(payload);
        match req.opcode {
            OP_TERMINATE_SESSION | OP_RESET_SESSIONS => {
                self.open = None;
                vec![reply(&req, 0, OP_ACK, 0, &[], false)]
            }
            OP_OPEN_FILE_RO => {
                let n = (req.size as usize).min(MAX_DATA);
                let path = &payload[HEADER_LEN..HEADER_LEN + n];
                let path = path.split(|&b| b == 0).next().unwrap_or(&[]);
                let path = path.split(|&b| b == b'?').next().unwrap_or(&[]);
                if path != PARAM_FILE.as_bytes() {
                    return vec![nak(&req, ERR_FILE_NOT_FOUND)];
                }
                let file = param_file(params);
                let len = (file.len() as u32).to_le_bytes();
                self.open = Some((req.session, file));
                vec![reply(&req, 0, OP_ACK, 0, &len, false)]
            }
            OP_READ_FILE | OP_BURST_READ_FILE => {
                let Some((session, file)) = &self.open else {
                    return vec![nak(&req, ERR_INVALID_SESSION)];
                };
                if *session != req.session {
                    return vec![nak(&req, ERR_INVALID_SESSION)];
                }
                let start = req.offset as usize;
                if start >= file.len() {
                    return vec![nak(&req, ERR_END_OF_FILE)];
                }
                if req.opcode == OP_READ_FILE {
                    let n = (req.size as usize).clamp(1, MAX_DATA);
                    let end = (start + n).min(file.len());
                    return vec![reply(&req, 0, OP_ACK, req.offset, &file[start..end], false)];
                }
                // A burst: the rest of the file, the last chunk marked complete.
                let chunks: Vec<_> = file[start..].chunks(MAX_DATA).collect();
                let last = chunks.len() - 1;
                chunks
                    .iter()
                    .enumerate()
                    .map(|(k, c)| {
                        let offset = (start + k * MAX_DATA) as u32;
                        reply(&req, k as u16, OP_ACK, offset, c, k == last)
                    })
                    .collect()
            }
            OP_LIST_DIRECTORY | OP_CALC_FILE_CRC32 => vec![nak(&req, ERR_FILE_NOT_FOUND)],
            _ => vec![nak(&req, ERR_UNKNOWN_COMMAND)],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params() -> Vec<ParamValue> {
        hexd_core::params::values(&hexd_core::config::Config::default())
    }

    fn request(seq: u16, session: u8, opcode: u8, offset: u32, data: &[u8]) -> Payload {
        let mut p = [0u8; 251];
        p[0..2].copy_from_slice(&seq.to_le_bytes());
        p[2] = session;
        p[3] = opcode;
        p[4] = data.len() as u8;
        p[8..12].copy_from_slice(&offset.to_le_bytes());
        p[HEADER_LEN..HEADER_LEN + data.len()].copy_from_slice(data);
        p
    }

    /// The decoder of MAVProxy's `param_ftp.ftp_param_decode`, in Rust.
    fn decode(data: &[u8]) -> Vec<(String, f32)> {
        assert_eq!(u16::from_le_bytes([data[0], data[1]]), 0x671b);
        let total = u16::from_le_bytes([data[4], data[5]]) as usize;
        let mut d = &data[6..];
        let mut last = Vec::new();
        let mut out = Vec::new();
        while !d.is_empty() {
            if d[0] == 0 {
                d = &d[1..];
                continue;
            }
            assert_eq!(d[0] & 0x0f, 4, "float");
            let name_len = ((d[1] >> 4) & 0x0f) as usize + 1;
            let common = (d[1] & 0x0f) as usize;
            let mut name = last[..common].to_vec();
            name.extend_from_slice(&d[2..2 + name_len]);
            let v = f32::from_le_bytes(d[2 + name_len..6 + name_len].try_into().unwrap());
            out.push((String::from_utf8(name.clone()).unwrap(), v));
            last = name;
            d = &d[6 + name_len..];
        }
        assert_eq!(out.len(), total);
        out
    }

    #[test]
    fn param_file_round_trips_every_parameter() {
        let p = params();
        let got = decode(&param_file(&p));
        assert_eq!(got.len(), p.len());
        for ((n, v), q) in got.iter().zip(&p) {
            assert_eq!((n.as_str(), *v), (q.name.as_str(), q.value as f32));
        }
    }

    #[test]
    fn open_burst_read_and_terminate_like_mavproxy() {
        let p = params();
        let mut s = Server::default();
        let open = request(
            10,
            3,
            OP_OPEN_FILE_RO,
            0,
            b"@PARAM/param.pck?withdefaults=1",
        );
        let r = s.handle(&open, &p);
        assert_eq!(r.len(), 1);
        let file = param_file(&p);
        assert_eq!((r[0][3], r[0][4], r[0][5]), (OP_ACK, 4, OP_OPEN_FILE_RO));
        assert_eq!(
            u32::from_le_bytes(r[0][12..16].try_into().unwrap()) as usize,
            file.len()
        );
        assert_eq!(u16::from_le_bytes([r[0][0], r[0][1]]), 11);
        // A burst from 0 returns the whole file, the last chunk marked complete.
        let r = s.handle(&request(11, 3, OP_BURST_READ_FILE, 0, &[]), &p);
        let mut got = Vec::new();
        for (k, c) in r.iter().enumerate() {
            assert_eq!(c[3], OP_ACK);
            assert_eq!(
                u32::from_le_bytes(c[8..12].try_into().unwrap()) as usize,
                got.len()
            );
            assert_eq!(
                c[6] == 1,
                k == r.len() - 1,
                "burst_complete on the last only"
            );
            got.extend_from_slice(&c[HEADER_LEN..HEADER_LEN + c[4] as usize]);
        }
        assert_eq!(got, file);
        // Past the end: EOF.
        let r = s.handle(
            &request(12, 3, OP_BURST_READ_FILE, file.len() as u32, &[]),
            &p,
        );
        assert_eq!((r[0][3], r[0][12]), (OP_NAK, ERR_END_OF_FILE));
        // ReadFile of a part.
        let r = s.handle(&request(13, 3, OP_READ_FILE, 2, &[0; 4]), &p);
        assert_eq!(&r[0][HEADER_LEN..HEADER_LEN + 4], &file[2..6]);
        // Another session: refused.
        let r = s.handle(&request(14, 9, OP_READ_FILE, 0, &[]), &p);
        assert_eq!((r[0][3], r[0][12]), (OP_NAK, ERR_INVALID_SESSION));
        let r = s.handle(&request(15, 3, OP_TERMINATE_SESSION, 0, &[]), &p);
        assert_eq!(r[0][3], OP_ACK);
        let r = s.handle(&request(16, 3, OP_READ_FILE, 0, &[]), &p);
        assert_eq!((r[0][3], r[0][12]), (OP_NAK, ERR_INVALID_SESSION));
    }

    #[test]
    fn everything_else_is_answered_at_once() {
        let p = params();
        let mut s = Server::default();
        for (op, path, err) in [
            (OP_OPEN_FILE_RO, &b"@SYS/uarts.txt"[..], ERR_FILE_NOT_FOUND),
            (OP_LIST_DIRECTORY, b"/", ERR_FILE_NOT_FOUND),
            (OP_CALC_FILE_CRC32, b"@PARAM/param.pck", ERR_FILE_NOT_FOUND),
            (6, b"x", ERR_UNKNOWN_COMMAND), // CreateFile
        ] {
            let r = s.handle(&request(65535, 0, op, 0, path), &p);
            assert_eq!(r.len(), 1);
            assert_eq!((r[0][3], r[0][5], r[0][12]), (OP_NAK, op, err));
            assert_eq!(u16::from_le_bytes([r[0][0], r[0][1]]), 0, "seq wraps");
        }
    }
}
