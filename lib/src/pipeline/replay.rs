//! Fits as steps of a journal ([`crate::checkpoint::journal`]: a target
//! search's, a sweep's quantized front): each fitted file kept as the
//! bytes of its `.sssf` file, read back on resume instead of being fitted
//! again.

use std::path::Path;

use serde_json::json;

use crate::checkpoint::journal::Journal;
use crate::checkpoint::{Checkpointer, Counts};
use crate::error::Result;
use crate::model::{AnyModel, Model, NmfModel, Representation};
use crate::pipeline::exit_fit::Pending;

/// A file's bytes, as the journal keeps them.
fn bytes_of(model: &impl Representation) -> Vec<u8> {
    let mut bytes = Vec::new();
    model
        .write_to(&mut bytes)
        .expect("writing to memory cannot fail");
    bytes
}

/// A tucker file fitted in `passes` passes over the data (`data_bytes`
/// each): the step `key`, fitted by `fit` or read back.
pub(crate) fn tucker(
    journal: &Journal,
    key: &str,
    data_bytes: u64,
    fit: impl FnOnce() -> Result<(Model, usize)>,
) -> Result<(Model, usize)> {
    let (model, passes, _) = tucker_pending(journal, key, data_bytes, || {
        fit().map(|(model, passes)| (model, passes, None))
    })?;
    Ok((model, passes))
}

/// [`tucker`] for a file whose measuring pass may be left pending (its
/// [`Pending`] kept beside it).
pub(crate) fn tucker_pending(
    journal: &Journal,
    key: &str,
    data_bytes: u64,
    fit: impl FnOnce() -> Result<(Model, usize, Option<Pending>)>,
) -> Result<(Model, usize, Option<Pending>)> {
    journal.step(
        key,
        |_| {
            let (model, passes, pending) = fit()?;
            let counts = Counts {
                passes,
                bytes_read: data_bytes * passes as u64,
            };
            Ok(((model, passes, pending), counts))
        },
        |(model, passes, pending)| {
            (
                json!({ "passes": passes, "pending": pending }),
                bytes_of(model),
            )
        },
        |meta, bytes| {
            let passes = meta["passes"].as_u64().ok_or(NOT_ITS_OWN)? as usize;
            let pending = match &meta["pending"] {
                serde_json::Value::Null => None,
                p => Some(serde_json::from_value(p.clone()).map_err(|e| e.to_string())?),
            };
            let model = Model::from_bytes(Path::new(key), bytes).map_err(|e| e.to_string())?;
            Ok((model, passes, pending))
        },
    )
}

/// A baseline's file, its passes and bytes read: the step `key`, fitted by
/// `fit` (given the checkpointer its passes stop at) or read back.
pub(crate) fn baseline(
    journal: &Journal,
    key: &str,
    fit: impl FnOnce(&Checkpointer) -> Result<(NmfModel, Counts)>,
) -> Result<(NmfModel, Counts)> {
    journal.step(
        key,
        |ckpt| {
            let (model, counts) = fit(ckpt)?;
            Ok(((model, counts), counts))
        },
        |(model, counts)| {
            (
                json!({"passes": counts.passes, "bytes_read": counts.bytes_read}),
                bytes_of(model),
            )
        },
        |meta, bytes| {
            let (Some(passes), Some(bytes_read)) =
                (meta["passes"].as_u64(), meta["bytes_read"].as_u64())
            else {
                return Err(NOT_ITS_OWN.into());
            };
            match AnyModel::from_bytes(Path::new(key), bytes).map_err(|e| e.to_string())? {
                AnyModel::Nmf(m) => Ok((
                    m,
                    Counts {
                        passes: passes as usize,
                        bytes_read,
                    },
                )),
                AnyModel::Tucker(_) => Err(NOT_ITS_OWN.into()),
            }
        },
    )
}

const NOT_ITS_OWN: &str = "its record is not a file of this step's kind";
