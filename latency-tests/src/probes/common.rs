//! What both probes read from their properties, and how they save their log.

use std::path::PathBuf;

use rt_executor::{ComponentError, ComponentResult, Context};

use super::log::ProbeLog;
use super::message::{Kind, Payload};

/// Properties common to both components.
#[derive(Debug, Clone)]
pub(crate) struct Common {
    pub(crate) kind: Kind,
    pub(crate) payload: Payload,
    pub(crate) capacity: usize,
    pub(crate) log: Option<PathBuf>,
}

pub(crate) fn bad(name: &str, value: &str, expected: &str) -> ComponentError {
    ComponentError::from(format!(
        "property '{name}' = '{value}' is not valid: expected {expected}"
    ))
}

impl Common {
    pub(crate) fn read(ctx: &Context) -> Result<Common, ComponentError> {
        let p = ctx.properties();
        let kind_s = p.get("kind").unwrap_or("data");
        let kind =
            Kind::parse(kind_s).ok_or_else(|| bad("kind", kind_s, "data, event or service"))?;
        let payload_s = p.get("payload").unwrap_or("int");
        let payload =
            Payload::parse(payload_s).ok_or_else(|| bad("payload", payload_s, "int or 1M"))?;
        let capacity = p.parse_or::<usize>("capacity", 100_000)?;
        let log = p.get("log").filter(|s| !s.is_empty()).map(PathBuf::from);
        Ok(Common {
            kind,
            payload,
            capacity,
            log,
        })
    }

    fn meta(&self, ctx: &Context, role: &str, extra: &str) -> String {
        format!(
            "component={} role={role} kind={} payload={}{extra}",
            ctx.name(),
            self.kind.as_str(),
            self.payload.as_str()
        )
    }
}

/// Writes `log` to the file named by property `log`, if any.
pub(crate) fn save(
    common: &Option<Common>,
    log: &ProbeLog,
    ctx: &Context,
    role: &str,
    extra: &str,
) -> ComponentResult {
    let Some(common) = common else {
        return Ok(());
    };
    if let Some(path) = &common.log {
        let meta = common.meta(ctx, role, extra);
        log.write_to(path, &meta).map_err(|e| {
            ComponentError::from(format!(
                "cannot write the latency log {}: {e}",
                path.display()
            ))
        })?;
    }
    Ok(())
}
