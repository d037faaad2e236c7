//! `spoolbench can scan` and `spoolbench can sdo`: a bench engineer's first CANopen tools, on
//! the master's async shell (`daemon::canopen_link`): which nodes answer (NMT state, device
//! type, identity, name), and one-off SDO reads and writes with abort codes by name.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{bail, Context as _};
use can_protocol::transport::{AnyTransport, TransportConfig};
use canopen::{DataType, NmtCommand, NmtState, NodeId, ObjectDictionary, SdoError, Value};
use daemon::canopen_link::{CanopenLink, LinkConfig, LinkError};

/// Arguments of `spoolbench can scan`.
#[derive(clap::Args, Debug)]
pub struct ScanArgs {
    /// Transport URL: socketcan:can0 or udp://LOCAL:PORT?remote=PEER:PORT.
    pub transport: String,
    /// Nodes to probe: a list and ranges, e.g. `1-127` or `1,32,64-70`.
    #[arg(long, default_value = "1-127")]
    pub nodes: String,
    /// How long each SDO answer is waited for, ms.
    #[arg(long, default_value_t = 1000)]
    pub timeout_ms: u64,
    /// Listen this long first for heartbeats and boot-ups, ms.
    #[arg(long, default_value_t = 200)]
    pub listen_ms: u64,
    /// First send NMT reset communication to all nodes and collect their boot-ups (every
    /// node goes to pre-operational: not on a running machine).
    #[arg(long)]
    pub reset: bool,
}

/// Arguments of `spoolbench can sdo`.
#[derive(clap::Args, Debug)]
pub struct SdoArgs {
    /// Transport URL: socketcan:can0 or udp://LOCAL:PORT?remote=PEER:PORT.
    pub transport: String,
    /// Node id, 1..=127.
    pub node: u8,
    /// read or write.
    pub op: SdoOp,
    /// Object: INDEX[:SUB], the index in hex (0x optional), the sub-index decimal or 0x hex;
    /// e.g. 0x1018:1, 6041, 0x1008.
    pub object: String,
    /// The value to write (numbers decimal or 0x hex; `str` as text; `bytes` as hex bytes).
    pub value: Option<String>,
    /// The value's type: u8 u16 u32 u64 i8 i16 i32 i64 f32 f64 bool str bytes; default: the
    /// EDS's (--eds), else for a read the raw bytes.
    #[arg(long = "type")]
    pub data_type: Option<String>,
    /// The device's EDS, for the object's type and name: a path, or `cia408` / `cia401` for
    /// the shipped files.
    #[arg(long)]
    pub eds: Option<String>,
    /// How long each SDO answer is waited for, ms.
    #[arg(long, default_value_t = 1000)]
    pub timeout_ms: u64,
}

/// Read or write.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum SdoOp {
    /// SDO upload.
    Read,
    /// SDO download.
    Write,
}

/// One node that answered a scan.
#[derive(Debug, Clone, PartialEq)]
pub struct ScannedNode {
    /// The node.
    pub node: NodeId,
    /// The state from its heartbeat or boot-up, if one was heard.
    pub state: Option<NmtState>,
    /// 0x1017 as read (None: not readable).
    pub heartbeat_ms: Option<u16>,
    /// 0x1000, or why not.
    pub device_type: Result<u32, SdoError>,
    /// 0x1018 subs 1-4 (vendor, product, revision, serial), each or why not.
    pub identity: [Result<u32, SdoError>; 4],
    /// 0x1008, or why not.
    pub name: Result<String, SdoError>,
}

/// What a scan found.
#[derive(Debug, Clone, PartialEq)]
pub struct ScanReport {
    /// The transport scanned.
    pub transport: String,
    /// Nodes probed.
    pub probed: usize,
    /// Nodes that answered SDO (with a value or an abort), by id.
    pub nodes: Vec<ScannedNode>,
    /// Nodes heard (heartbeat, boot-up) that did not answer SDO (e.g. stopped).
    pub heard_only: Vec<(NodeId, Option<NmtState>)>,
}

/// Parses a node list such as `1-127` or `1,32,64-70`.
pub fn parse_nodes(s: &str) -> anyhow::Result<Vec<NodeId>> {
    let mut out = Vec::new();
    for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let (a, b) = part.split_once('-').unwrap_or((part, part));
        let (a, b): (u8, u8) = (
            a.trim()
                .parse()
                .with_context(|| format!("--nodes {s:?}: {a:?} is not a node id"))?,
            b.trim()
                .parse()
                .with_context(|| format!("--nodes {s:?}: {b:?} is not a node id"))?,
        );
        if a > b {
            bail!("--nodes {s:?}: range {a}-{b} runs backwards");
        }
        for n in a..=b {
            let id = NodeId::new(n)
                .map_err(|_| anyhow::anyhow!("--nodes {s:?}: {n} is not within 1..=127"))?;
            if !out.contains(&id) {
                out.push(id);
            }
        }
    }
    if out.is_empty() {
        bail!("--nodes {s:?}: no node");
    }
    Ok(out)
}

/// Parses `INDEX[:SUB]`.
pub fn parse_object(s: &str) -> anyhow::Result<(u16, u8)> {
    let (i, sub) = s.split_once(':').unwrap_or((s, "0"));
    let hex = i.trim().trim_start_matches("0x").trim_start_matches("0X");
    let index = u16::from_str_radix(hex, 16)
        .with_context(|| format!("object {s:?}: index {i:?} is not a 16-bit hex number"))?;
    let sub = sub.trim();
    let sub = match sub.strip_prefix("0x").or_else(|| sub.strip_prefix("0X")) {
        Some(h) => u8::from_str_radix(h, 16),
        None => sub.parse(),
    }
    .with_context(|| format!("object {s:?}: sub-index {sub:?} is not within 0..=255"))?;
    Ok((index, sub))
}

/// The data type a `--type` word names.
pub fn parse_type(s: &str) -> anyhow::Result<DataType> {
    Ok(match s.to_ascii_lowercase().as_str() {
        "u8" => DataType::Unsigned8,
        "u16" => DataType::Unsigned16,
        "u32" => DataType::Unsigned32,
        "u64" => DataType::Unsigned64,
        "i8" => DataType::Integer8,
        "i16" => DataType::Integer16,
        "i32" => DataType::Integer32,
        "i64" => DataType::Integer64,
        "f32" => DataType::Real32,
        "f64" => DataType::Real64,
        "bool" => DataType::Boolean,
        "str" => DataType::VisibleString,
        "bytes" => DataType::OctetString,
        _ => bail!(
            "--type {s:?}: expected u8, u16, u32, u64, i8, i16, i32, i64, f32, f64, bool, str or bytes"
        ),
    })
}

/// The value of `text` as `t`.
pub fn parse_value(text: &str, t: DataType) -> anyhow::Result<Value> {
    let bad = |why: &str| anyhow::anyhow!("value {text:?} for {}: {why}", t.name());
    let int = |s: &str| -> Option<i128> {
        let (neg, s) = match s.strip_prefix('-') {
            Some(r) => (true, r),
            None => (false, s),
        };
        let v = match s.strip_prefix("0x").or_else(|| s.strip_prefix("0X")) {
            Some(h) => i128::from_str_radix(h, 16).ok()?,
            None => s.parse::<i128>().ok()?,
        };
        if neg {
            v.checked_neg()
        } else {
            Some(v)
        }
    };
    Ok(match t {
        DataType::Boolean => match text {
            "1" | "true" => Value::Bool(true),
            "0" | "false" => Value::Bool(false),
            _ => return Err(bad("expected true/false or 1/0")),
        },
        DataType::Real32 => Value::F32(text.parse().map_err(|_| bad("not a number"))?),
        DataType::Real64 => Value::F64(text.parse().map_err(|_| bad("not a number"))?),
        DataType::VisibleString => Value::Text(text.to_owned()),
        DataType::OctetString | DataType::Domain | DataType::UnicodeString => {
            let hex: String = text.chars().filter(|c| !c.is_whitespace()).collect();
            // checked before slicing by byte: a multi-byte character would split
            if !hex.chars().all(|c| c.is_ascii_hexdigit()) {
                return Err(bad("not hex bytes"));
            }
            if !hex.len().is_multiple_of(2) {
                return Err(bad("an odd number of hex digits"));
            }
            let bytes: Result<Vec<u8>, _> = (0..hex.len())
                .step_by(2)
                .map(|i| u8::from_str_radix(&hex[i..i + 2], 16))
                .collect();
            Value::Bytes(bytes.map_err(|_| bad("not hex bytes"))?)
        }
        _ if t.signed() => {
            let v = int(text).ok_or_else(|| bad("not an integer"))?;
            Value::Int(i64::try_from(v).map_err(|_| bad("out of range"))?)
        }
        _ => {
            let v = int(text).ok_or_else(|| bad("not an integer"))?;
            Value::Uint(u64::try_from(v).map_err(|_| bad("negative or out of range"))?)
        }
    })
}

/// The dictionary `--eds` names.
pub fn load_eds(s: &str) -> anyhow::Result<ObjectDictionary> {
    Ok(match s {
        "cia408" => canopen::shipped::CIA408_VALVE.load()?,
        "cia401" => canopen::shipped::CIA401_IO.load()?,
        path => canopen::eds::load(&PathBuf::from(path))?,
    })
}

fn u32_of(r: Result<Vec<u8>, SdoError>) -> Result<u32, SdoError> {
    r.map(|b| {
        let mut x = [0u8; 4];
        let n = b.len().min(4);
        x[..n].copy_from_slice(&b[..n]);
        u32::from_le_bytes(x)
    })
}

/// The device profile a device type 0x1000 names (its low 16 bits, CiA 301 §7.5.2.1).
pub fn profile_name(device_type: u32) -> &'static str {
    match device_type & 0xFFFF {
        0 => "no profile",
        401 => "CiA 401 I/O module",
        402 => "CiA 402 drive",
        404 => "CiA 404 measuring device",
        406 => "CiA 406 encoder",
        408 => "CiA 408 fluid power",
        _ => "other profile",
    }
}

fn nmt_name(s: Option<NmtState>) -> &'static str {
    match s {
        Some(NmtState::PreOperational) => "pre-operational",
        Some(NmtState::Operational) => "operational",
        Some(NmtState::Stopped) => "stopped",
        Some(NmtState::Initialising) => "initialising",
        None => "?",
    }
}

/// Opens the transport of a URL.
async fn open(url: &str, timeout_ms: u64) -> anyhow::Result<CanopenLink<AnyTransport>> {
    let config: TransportConfig = url.parse()?;
    if let TransportConfig::Udp { remote: None, .. } = &config {
        bail!("{url}: a CANopen master speaks first: give remote=PEER:PORT (e.g. udp://127.0.0.1:0?remote=127.0.0.1:20001)");
    }
    let transport = AnyTransport::open_config(&config)
        .await
        .with_context(|| format!("opening {url}"))?;
    Ok(CanopenLink::new(
        transport,
        LinkConfig {
            sdo_timeout: Duration::from_millis(timeout_ms.max(1)),
        },
    ))
}

/// Runs a scan.
pub async fn scan(a: &ScanArgs) -> anyhow::Result<ScanReport> {
    let nodes = parse_nodes(&a.nodes)?;
    let mut link = open(&a.transport, a.timeout_ms).await?;
    if a.reset {
        link.nmt(NmtCommand::ResetCommunication, None).await?;
        // boot-ups come within the devices' reset time; the SDO timeout is its measure here
        link.listen(Duration::from_millis(a.timeout_ms.max(a.listen_ms)))
            .await?;
    } else {
        link.listen(Duration::from_millis(a.listen_ms)).await?;
    }
    let probes: Vec<(NodeId, u16, u8)> = nodes.iter().map(|&n| (n, 0x1000, 0)).collect();
    let types = link.sdo_read_many(&probes).await?;
    // a node that aborts the read of 0x1000 is there all the same
    let answered: Vec<(NodeId, Result<Vec<u8>, SdoError>)> = nodes
        .iter()
        .zip(types)
        .filter(|(_, r)| !matches!(r, Err(SdoError::Timeout { .. })))
        .map(|(n, r)| (*n, r))
        .collect();
    let mut reads = Vec::new();
    for (n, _) in &answered {
        for sub in 1..=4 {
            reads.push((*n, 0x1018, sub));
        }
        reads.push((*n, 0x1008, 0));
        reads.push((*n, 0x1017, 0));
    }
    let mut rest = link.sdo_read_many(&reads).await?.into_iter();
    let mut found = Vec::new();
    for (node, t) in answered {
        let mut next = || {
            rest.next().unwrap_or(Err(SdoError::Cancelled {
                sent: canopen::AbortCode::GENERAL,
            }))
        };
        let identity = [
            u32_of(next()),
            u32_of(next()),
            u32_of(next()),
            u32_of(next()),
        ];
        let name = next().map(|b| {
            String::from_utf8_lossy(&b)
                .trim_end_matches('\0')
                .to_owned()
        });
        let heartbeat_ms = next().ok().map(|b| {
            let mut x = [0u8; 2];
            let n = b.len().min(2);
            x[..n].copy_from_slice(&b[..n]);
            u16::from_le_bytes(x)
        });
        found.push(ScannedNode {
            node,
            state: None,
            heartbeat_ms,
            device_type: u32_of(t),
            identity,
            name,
        });
    }
    // a node with a heartbeat we have not heard yet: wait one and a half of its periods
    let wait_ms = found
        .iter()
        .filter(|n| link.heard().get(&n.node).and_then(|h| h.state).is_none())
        .filter_map(|n| n.heartbeat_ms.filter(|&ms| ms > 0))
        .max()
        .map_or(0, |ms| (u64::from(ms) * 3 / 2).min(5000));
    if wait_ms > 0 {
        link.listen(Duration::from_millis(wait_ms)).await?;
    }
    for n in &mut found {
        n.state = link.heard().get(&n.node).and_then(|h| h.state);
    }
    let heard_only = link
        .heard()
        .iter()
        .filter(|(id, _)| nodes.contains(id) && !found.iter().any(|n| n.node == **id))
        .map(|(id, h)| (*id, h.state))
        .collect();
    Ok(ScanReport {
        transport: a.transport.clone(),
        probed: nodes.len(),
        nodes: found,
        heard_only,
    })
}

/// The scan as printed.
pub fn render_scan(r: &ScanReport) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:>4}  {:<30} {:<34} {:<10} {:<10} {:<10} {:<10}  name (0x1008)",
        "node", "NMT state", "device type (0x1000)", "vendor", "product", "revision", "serial"
    );
    let hex = |r: &Result<u32, SdoError>| match r {
        Ok(v) => format!("0x{v:08X}"),
        Err(SdoError::ServerAbort(_)) => "-".to_owned(),
        Err(_) => "?".to_owned(),
    };
    for n in &r.nodes {
        let state = match (n.state, n.heartbeat_ms) {
            (Some(st), _) => nmt_name(Some(st)).to_owned(),
            (None, Some(0)) => "answers SDO (heartbeat off)".to_owned(),
            (None, _) => "answers SDO (no heartbeat heard)".to_owned(),
        };
        let dt = match &n.device_type {
            Ok(v) => format!("0x{v:08X} {}", profile_name(*v)),
            Err(e) => format!("- ({})", e.abort_code()),
        };
        let name = match &n.name {
            Ok(t) => format!("{t:?}"),
            Err(e) => format!("- ({})", e.abort_code()),
        };
        let _ = writeln!(
            s,
            "{:>4}  {:<30} {:<34} {:<10} {:<10} {:<10} {:<10}  {}",
            n.node.get(),
            state,
            dt,
            hex(&n.identity[0]),
            hex(&n.identity[1]),
            hex(&n.identity[2]),
            hex(&n.identity[3]),
            name
        );
    }
    for (id, st) in &r.heard_only {
        let _ = writeln!(
            s,
            "{:>4}  {:<30} (heard on 0x{:03X}, no SDO answer)",
            id.get(),
            nmt_name(*st),
            0x700 + u16::from(id.get())
        );
    }
    let _ = writeln!(
        s,
        "{} of {} nodes answered on {}",
        r.nodes.len(),
        r.probed,
        r.transport
    );
    s
}

/// `spoolbench can scan`: exit 0 when a node answered, 1 when none did.
pub fn run_scan(a: ScanArgs) -> anyhow::Result<ExitCode> {
    let rt = runtime()?;
    let report = rt.block_on(scan(&a))?;
    print!("{}", render_scan(&report));
    Ok(if report.nodes.is_empty() {
        eprintln!(
            "spoolbench can scan: no node answered within {} ms on {}",
            a.timeout_ms, a.transport
        );
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}

fn runtime() -> anyhow::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the tokio runtime")
}

/// What `can sdo` did, for printing.
#[derive(Debug, Clone, PartialEq)]
pub enum SdoOutcome {
    /// Read: the bytes and, with a type, the value.
    Read {
        /// What was read.
        bytes: Vec<u8>,
        /// Its value, when the type is known.
        value: Option<Value>,
    },
    /// Written.
    Written,
}

/// Runs one `can sdo`; the object's printable name comes with the error.
pub async fn sdo(a: &SdoArgs) -> anyhow::Result<(String, Result<SdoOutcome, LinkError>)> {
    let node = NodeId::new(a.node)
        .map_err(|_| anyhow::anyhow!("node {} is not within 1..=127", a.node))?;
    let (index, sub) = parse_object(&a.object)?;
    let od = a.eds.as_deref().map(load_eds).transpose()?;
    let var = od.as_ref().and_then(|od| od.variable(index, sub));
    let what = match &od {
        Some(od) => od.describe(index, sub),
        None => format!("0x{index:04X} sub {sub}"),
    };
    let data_type = match (&a.data_type, var) {
        (Some(t), _) => Some(parse_type(t)?),
        (None, Some(v)) => Some(v.data_type),
        (None, None) => None,
    };
    let payload = match (a.op, &a.value) {
        (SdoOp::Write, Some(text)) => {
            let t = data_type.ok_or_else(|| {
                anyhow::anyhow!("write {what}: give --type (u8, u16, ..., str, bytes) or --eds")
            })?;
            let v = parse_value(text, t)?;
            Some(v.encode(t).with_context(|| format!("write {what}"))?)
        }
        (SdoOp::Write, None) => bail!("write {what}: the VALUE to write is missing"),
        (SdoOp::Read, Some(v)) => bail!("read {what}: unexpected value {v:?}"),
        (SdoOp::Read, None) => None,
    };
    let mut link = open(&a.transport, a.timeout_ms).await?;
    let result = match payload {
        Some(bytes) => link
            .sdo_write(node, index, sub, &bytes)
            .await
            .map(|()| SdoOutcome::Written),
        None => link.sdo_read(node, index, sub).await.map(|bytes| {
            let value = data_type.and_then(|t| Value::decode(t, &bytes).ok());
            SdoOutcome::Read { bytes, value }
        }),
    };
    Ok((what, result))
}

/// The read value as printed: the value with its type, or the raw bytes and their readings.
pub fn render_read(what: &str, bytes: &[u8], value: Option<&Value>) -> String {
    let hex: Vec<String> = bytes.iter().map(|b| format!("{b:02X}")).collect();
    let mut s = format!("{what}: ");
    match value {
        Some(Value::Uint(v)) => {
            let _ = write!(s, "{v} (0x{v:X})");
        }
        Some(v) => {
            let _ = write!(s, "{v}");
        }
        None => {
            let _ = write!(s, "{} bytes [{}]", bytes.len(), hex.join(" "));
            if (1..=8).contains(&bytes.len()) {
                let mut x = [0u8; 8];
                x[..bytes.len()].copy_from_slice(bytes);
                let v = u64::from_le_bytes(x);
                let _ = write!(s, " = {v} (0x{v:X}) unsigned");
            }
            if bytes.len() > 4 && bytes.iter().all(|b| b.is_ascii_graphic() || *b == b' ') {
                let _ = write!(s, " = {:?}", String::from_utf8_lossy(bytes));
            }
        }
    }
    s
}

/// `spoolbench can sdo`: exit 0 when done, 1 on an abort or a timeout (named on stderr).
pub fn run_sdo(a: SdoArgs) -> anyhow::Result<ExitCode> {
    let rt = runtime()?;
    let (what, result) = rt.block_on(sdo(&a))?;
    match result {
        Ok(SdoOutcome::Read { bytes, value }) => {
            println!("{}", render_read(&what, &bytes, value.as_ref()));
            Ok(ExitCode::SUCCESS)
        }
        Ok(SdoOutcome::Written) => {
            println!("{what}: written");
            Ok(ExitCode::SUCCESS)
        }
        Err(LinkError::Sdo {
            what: op, error, ..
        }) => {
            eprintln!("spoolbench can sdo: node {} {op} {what}: {error}", a.node);
            Ok(ExitCode::from(1))
        }
        Err(e) => Err(e.into()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arguments_parse_and_bad_ones_are_named() {
        assert_eq!(parse_object("0x1018:2").unwrap(), (0x1018, 2));
        assert_eq!(parse_object("6041").unwrap(), (0x6041, 0));
        assert_eq!(parse_object("0x1A00:0x1").unwrap(), (0x1A00, 1));
        assert!(parse_object("0x10000")
            .unwrap_err()
            .to_string()
            .contains("index"));
        assert!(parse_object("0x1018:300")
            .unwrap_err()
            .to_string()
            .contains("sub-index"));
        let n = parse_nodes("1,32, 64-66").unwrap();
        assert_eq!(
            n.iter().map(|n| n.get()).collect::<Vec<_>>(),
            [1, 32, 64, 65, 66]
        );
        assert!(parse_nodes("0-3").is_err() && parse_nodes("5-2").is_err());
        assert_eq!(parse_nodes("1-127").unwrap().len(), 127);
        let t = parse_type("i16").unwrap();
        assert_eq!(parse_value("-0x10", t).unwrap(), Value::Int(-16));
        assert!(parse_value("40000", t).unwrap().encode(t).is_err());
        assert!(parse_value("-1", parse_type("u8").unwrap()).is_err());
        assert_eq!(
            parse_value("de ad", parse_type("bytes").unwrap()).unwrap(),
            Value::Bytes(vec![0xDE, 0xAD])
        );
        // non-hex and multi-byte characters are named errors, not a panic on a split character
        let bytes = parse_type("bytes").unwrap();
        for text in ["a\u{e9}b", "zz", "\u{e9}\u{e9}"] {
            let e = parse_value(text, bytes).unwrap_err().to_string();
            assert!(e.contains("not hex bytes"), "{text:?}: {e}");
        }
        let huge = format!("--{}", i128::MIN.unsigned_abs());
        assert!(parse_value(&huge, parse_type("i64").unwrap()).is_err());
        assert!(parse_type("u12").unwrap_err().to_string().contains("u16"));
        assert_eq!(profile_name(0x000F_0191), "CiA 401 I/O module");
    }

    #[test]
    fn raw_reads_show_their_readings() {
        let s = render_read("0x1000 sub 0", &[0x98, 0x01, 0, 0], None);
        assert!(
            s.contains("[98 01 00 00]") && s.contains("408 (0x198)"),
            "{s}"
        );
        let s = render_read("0x1008", b"valve one", None);
        assert!(s.contains("\"valve one\""), "{s}");
        let s = render_read("x", &[1, 0], Some(&Value::Uint(1)));
        assert_eq!(s, "x: 1 (0x1)");
    }
}
