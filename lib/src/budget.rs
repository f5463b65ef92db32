//! Memory budgets: parsing `512M` / `2G`, the default, and the baseline the
//! process needs beyond any stage's accounting. How a budget is split
//! between a stage's resident state and the row-block buffers is
//! `stream::BlockPlan::within`.

/// The default `--mem-budget`: 1 GiB.
pub const DEFAULT_BUDGET: u64 = 1 << 30;

/// What the process itself needs beyond any stage's accounting (code, stacks,
/// allocator slack), reserved off the top of every budget.
pub const BASELINE: u64 = 12 << 20;

/// Parses a size: a number with an optional binary suffix K, M, G, T (also
/// KiB, MB, ...; all powers of 1024), e.g. `512M`, `2G`, `1.5G`, `1073741824`.
/// The error says what is wrong with `text`, for the caller to attribute.
pub fn parse_size(text: &str) -> std::result::Result<u64, String> {
    let bad = |reason: &str| format!("'{text}' {reason} (examples: 512M, 2G, 1073741824)");
    let t = text.trim();
    let split = t
        .find(|c: char| !(c.is_ascii_digit() || c == '.'))
        .unwrap_or(t.len());
    let (num, suffix) = t.split_at(split);
    let value: f64 = num.parse().map_err(|_| bad("is not a number"))?;
    let unit: u64 = match suffix.trim().to_ascii_uppercase().as_str() {
        "" | "B" => 1,
        "K" | "KB" | "KIB" => 1 << 10,
        "M" | "MB" | "MIB" => 1 << 20,
        "G" | "GB" | "GIB" => 1 << 30,
        "T" | "TB" | "TIB" => 1 << 40,
        _ => return Err(bad("has an unknown unit")),
    };
    let bytes = value * unit as f64;
    if !bytes.is_finite() || !(1.0..=1e18).contains(&bytes) {
        return Err(bad("is out of range"));
    }
    Ok(bytes as u64)
}

/// Human-readable size in binary units.
pub fn human(bytes: u64) -> String {
    let b = bytes as f64;
    if b >= (1u64 << 50) as f64 {
        format!("{:.2} PiB", b / (1u64 << 50) as f64)
    } else if b >= (1u64 << 40) as f64 {
        format!("{:.2} TiB", b / (1u64 << 40) as f64)
    } else if b >= (1u64 << 30) as f64 {
        format!("{:.2} GiB", b / (1u64 << 30) as f64)
    } else if b >= (1 << 20) as f64 {
        format!("{:.1} MiB", b / (1 << 20) as f64)
    } else if b >= 1024.0 {
        format!("{:.1} KiB", b / 1024.0)
    } else {
        format!("{bytes} B")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_read_as_a_person_writes_them() {
        assert_eq!(human(512), "512 B");
        assert_eq!(human(3 << 20), "3.0 MiB");
        assert_eq!(human(5 << 30), "5.00 GiB");
        assert_eq!(human(3 << 40), "3.00 TiB");
        assert_eq!(human(1_176_120_000_000_128), "1.04 PiB");
    }

    #[test]
    fn sizes_parse() {
        assert_eq!(parse_size("512M").unwrap(), 512 << 20);
        assert_eq!(parse_size("2G").unwrap(), 2 << 30);
        assert_eq!(parse_size("1.5GiB").unwrap(), 3 << 29);
        assert_eq!(parse_size("4096").unwrap(), 4096);
        assert!(parse_size("lots").is_err());
        assert!(parse_size("12Q").is_err());
        assert!(parse_size("0").is_err());
    }
}
