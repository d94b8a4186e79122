//! Reading a recording back with the Rerun SDK's own decoder: every logged row with its entity, its frame and
//! the number of instances of each component, plus the bytes of an image buffer. For tests and tools that check
//! what a recording holds without a viewer.

use std::collections::BTreeMap;
use std::io::BufReader;
use std::path::Path;

use rerun::external::arrow::array::{Array, AsArray};
use rerun::external::arrow::datatypes::UInt8Type;
use rerun::external::re_log_encoding::DecoderApp;
use rerun::log::{Chunk, LogMsg};

use crate::error::{RerunError, Result};
use crate::paths;

/// One row of one entity, as logged.
#[derive(Clone, Debug, PartialEq)]
pub struct LoggedRow {
    /// The entity path, with its leading `/` (`/world/camera/depth`).
    pub entity: String,
    /// Its index on the `frame` timeline; `None` for static rows and rows without that timeline.
    pub frame: Option<i64>,
    /// Component (`Archetype:field`, e.g. `Points2D:positions`) → instances in this row.
    pub instances: BTreeMap<String, usize>,
    /// The bytes of the row's image buffer (`Image:buffer` or `DepthImage:buffer`), if it has one.
    pub buffer: Option<Vec<u8>>,
}

/// Every row of the recording at `path`, in file order.
pub fn read_rows(path: &Path) -> Result<Vec<LoggedRow>> {
    let error = |what: &'static str, e: &dyn std::fmt::Display| RerunError::Sdk {
        path: path.to_path_buf(),
        what,
        reason: e.to_string(),
    };
    let file = std::fs::File::open(path).map_err(|e| error("opening the recording", &e))?;
    let mut rows = Vec::new();
    for message in DecoderApp::decode_lazy(BufReader::new(file)) {
        let message = message.map_err(|e| error("decoding the recording", &e))?;
        let LogMsg::ArrowMsg(_, arrow) = message else { continue };
        let chunk = Chunk::from_arrow_msg(&arrow).map_err(|e| error("decoding a chunk", &e))?;
        let frames = chunk.timelines().get(&paths::FRAME_TIMELINE.into()).map(|t| t.times_raw().to_vec());
        for row in 0..chunk.num_rows() {
            let mut instances = BTreeMap::new();
            let mut buffer = None;
            for column in chunk.components().0.values() {
                let list = &column.list_array;
                if list.is_null(row) {
                    continue;
                }
                let name = column.descriptor.component.to_string();
                let values = list.value(row);
                instances.insert(name.clone(), values.len());
                if name.ends_with(":buffer")
                    && let Some(blobs) = values.as_list_opt::<i32>()
                    && !blobs.is_empty()
                    && let Some(bytes) = blobs.value(0).as_primitive_opt::<UInt8Type>()
                {
                    buffer = Some(bytes.values().to_vec());
                }
            }
            let frame = frames.as_ref().and_then(|f| f.get(row).copied());
            rows.push(LoggedRow { entity: chunk.entity_path().to_string(), frame, instances, buffer });
        }
    }
    Ok(rows)
}
