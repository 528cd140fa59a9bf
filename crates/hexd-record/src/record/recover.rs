//! Recovering an unfinished recording up to its last complete chunk.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

use serde::Serialize;

use super::{CHUNK_BYTES, RecordError};

/// What [`recover`] kept.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Recovered {
    /// Messages copied into the new file.
    pub messages: u64,
    /// Metadata records copied.
    pub metadata: u64,
    /// The input was a finished MCAP file already (nothing was lost).
    pub input_complete: bool,
    /// Why reading the input stopped early (a torn last chunk, a truncated record …), if it did.
    pub stopped_at: Option<String>,
}

/// `hexd record recover IN OUT`: copy every message of a recording that did not finish (a crash,
/// SIGKILL, power cut, full disk) into a new, finished MCAP file at `output` (never
/// overwriting), which every MCAP reader opens, summary and index included.
///
/// The recording writer closes a chunk at [`CHUNK_BYTES`] or [`FLUSH_EVERY`] and syncs it, so an
/// unfinished file is a valid MCAP prefix: header, schemas, channels, metadata and whole chunks,
/// then at most one torn chunk. Reading stops at the first record that is cut short or whose
/// chunk CRC does not match; everything before it is kept.
pub fn recover(input: &Path, output: &Path) -> Result<Recovered, RecordError> {
    let io = |path: &Path| {
        let shown = path.display().to_string();
        move |e: std::io::Error| RecordError::Io {
            path: shown,
            source: e,
        }
    };
    let bytes = std::fs::read(input).map_err(io(input))?;
    let input_complete = mcap::Summary::read(&bytes).is_ok_and(|s| s.is_some());
    let lenient = mcap::read::Options::IgnoreEndMagic | mcap::read::Options::ValidateChunkCrcs;
    let file = File::options()
        .write(true)
        .create_new(true)
        .open(output)
        .map_err(|e| {
            if e.kind() == std::io::ErrorKind::AlreadyExists {
                RecordError::Exists(output.display().to_string())
            } else {
                io(output)(e)
            }
        })?;
    let result = (|| {
        let mut w = mcap::WriteOptions::new()
            .profile("")
            .library(concat!("hexd ", env!("CARGO_PKG_VERSION"), " (recovered)"))
            .compression(Some(mcap::Compression::Zstd))
            .compression_threads(0)
            .chunk_size(Some(CHUNK_BYTES))
            .create(BufWriter::new(file))?;
        let mut metadata = 0u64;
        for r in mcap::read::LinearReader::new_with_options(&bytes, lenient)? {
            match r {
                Ok(mcap::records::Record::Metadata(m)) => {
                    w.write_metadata(&m)?;
                    metadata += 1;
                }
                Ok(_) => {}
                Err(_) => break,
            }
        }
        let mut messages = 0u64;
        let mut stopped_at = None;
        for m in mcap::MessageStream::new_with_options(&bytes, lenient)? {
            match m {
                Ok(m) => {
                    w.write(&m)?;
                    messages += 1;
                }
                Err(e) => {
                    stopped_at = Some(e.to_string());
                    break;
                }
            }
        }
        w.finish()?;
        let mut out = w.into_inner();
        out.flush().map_err(io(output))?;
        out.get_ref().sync_all().map_err(io(output))?;
        Ok(Recovered {
            messages,
            metadata,
            input_complete,
            stopped_at,
        })
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(output);
    }
    result
}
