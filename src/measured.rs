//! Measured (and published simulated) property values of compositions, as CSV.
//!
//! Format (one row per composition and property; header required, column order free):
//!
//! ```text
//! composition,cox_wt,wc_wt,ni_wt,property,mean,std,specimens,source
//! CoX100,100,0,0,trs_mpa,1120,38,10,Figure 8a
//! ```
//!
//! * `property` is one of `trs_mpa` (three-point bending TRS, MPa), `ucs_mpa` (uniaxial compressive
//!   strength, MPa) and `e_gpa` (elastic modulus from compression, GPa);
//! * `cox_wt + wc_wt + ni_wt` must be 100 (within 1e-6);
//! * `std` may be empty (not published); `specimens` and `source` may be empty;
//! * `mean` and `std` are positive, `std` at most the mean, and a value above
//!   [`Property::plausible_max`] (20,000 MPa, 2,000 GPa) is refused as one in another unit;
//! * a line whose first non-blank character is `#` is a comment, blank lines are skipped, and a
//!   line ends at LF, CR LF or CR; the file is UTF-8 (a byte-order mark is allowed).
//!
//! Every error names the file, the line (1-based, the header is line 1) and the column.

use crate::material::Composition;
use serde::Serialize;
use std::path::Path;

/// A CSV error: file, line (0: the file as a whole, printed without one), column and message.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{file}{}{}: {message}", if *line > 0 { format!(":{line}") } else { String::new() }, column.as_ref().map(|c| format!(": column `{c}`")).unwrap_or_default())]
pub struct MeasuredError {
    pub file: String,
    pub line: usize,
    pub column: Option<String>,
    pub message: String,
}

/// A measured property.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
pub enum Property {
    /// Transverse rupture strength from three-point bending, MPa.
    #[serde(rename = "trs_mpa")]
    Trs,
    /// Uniaxial compressive strength, MPa.
    #[serde(rename = "ucs_mpa")]
    Ucs,
    /// Elastic modulus, GPa: compared with the compression modulus by default and with the bending
    /// beams' with `--e-from bending` (the paper measured its E_c in bending), docs/CALIBRATION.md.
    #[serde(rename = "e_gpa")]
    E,
}

impl Property {
    pub const ALL: [Property; 3] = [Property::Trs, Property::Ucs, Property::E];
    /// The CSV name.
    pub fn key(self) -> &'static str {
        match self {
            Property::Trs => "trs_mpa",
            Property::Ucs => "ucs_mpa",
            Property::E => "e_gpa",
        }
    }
    pub fn parse(s: &str) -> Option<Property> {
        match s.trim() {
            "trs_mpa" => Some(Property::Trs),
            "ucs_mpa" => Some(Property::Ucs),
            "e_gpa" => Some(Property::E),
            _ => None,
        }
    }
    /// Accepts the short names of `--properties` (trs, ucs, e) and the CSV names.
    pub fn parse_short(s: &str) -> Option<Property> {
        match s.trim().to_ascii_lowercase().as_str() {
            "trs" | "trs_mpa" => Some(Property::Trs),
            "ucs" | "ucs_mpa" => Some(Property::Ucs),
            "e" | "e_gpa" => Some(Property::E),
            _ => None,
        }
    }
    pub fn unit(self) -> &'static str {
        match self {
            Property::Trs | Property::Ucs => "MPa",
            Property::E => "GPa",
        }
    }
    pub fn title(self) -> &'static str {
        match self {
            Property::Trs => "TRS",
            Property::Ucs => "UCS",
            Property::E => "E",
        }
    }
    /// The largest value a file may give, in [`Property::unit`]: far above any metal matrix (a
    /// cemented carbide's TRS is about 4,000 MPa, its UCS about 7,000 MPa; diamond's modulus is about
    /// 1,200 GPa), so a larger value is a value in another unit (Pa, kPa, or MPa for a modulus).
    pub fn plausible_max(self) -> f64 {
        match self {
            Property::Trs | Property::Ucs => 20_000.0,
            Property::E => 2_000.0,
        }
    }
}

/// A value of `p` above [`Property::plausible_max`] as an error message, or None.
fn implausible(p: Property, v: f64) -> Option<String> {
    (v > p.plausible_max()).then(|| {
        format!(
            "{v} {} for {} is more than any metal matrix reaches (at most {} {}): is it in another unit?",
            p.unit(),
            p.key(),
            p.plausible_max(),
            p.unit()
        )
    })
}

/// Whether `line` leaves a quoted field open: a field is quoted when its first character is `"`
/// (as the CSV reader has it: a quote later in a field is a character of it), and it is closed by
/// a `"` that is not doubled.
fn leaves_quote_open(line: &str) -> bool {
    let b = line.as_bytes();
    let mut k = 0;
    loop {
        // at the start of a field
        if k < b.len() && b[k] == b'"' {
            k += 1;
            loop {
                if k >= b.len() {
                    return true;
                }
                if b[k] == b'"' {
                    if k + 1 < b.len() && b[k + 1] == b'"' {
                        k += 2;
                        continue;
                    }
                    k += 1;
                    break;
                }
                k += 1;
            }
        }
        match b[k.min(b.len())..].iter().position(|&c| c == b',') {
            Some(d) => k += d + 1,
            None => return false,
        }
    }
}

/// One measured row.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MeasuredRow {
    /// Line in the file (1-based).
    pub line: usize,
    pub composition_name: String,
    pub composition: Composition,
    pub property: Property,
    pub mean: f64,
    /// Standard deviation of the measurement (None: not published).
    pub std: Option<f64>,
    pub specimens: Option<u32>,
    pub source: String,
}

/// A measured file.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MeasuredSet {
    pub file: String,
    pub rows: Vec<MeasuredRow>,
}

/// Required columns of a measured file.
pub const MEASURED_COLUMNS: [&str; 7] = ["composition", "cox_wt", "wc_wt", "ni_wt", "property", "mean", "std"];
/// Optional columns of a measured-data file (specimens: the count behind each mean; source: free text).
pub const MEASURED_OPTIONAL_COLUMNS: [&str; 2] = ["specimens", "source"];
/// Required columns of a simulated-values file (the paper's PFC2D values).
pub const SIMULATED_COLUMNS: [&str; 6] = ["composition", "cox_wt", "wc_wt", "ni_wt", "property", "simulated"];

/// Same composition (wt% within 1e-6).
pub fn same_composition(a: &Composition, b: &Composition) -> bool {
    (a.cox_wt - b.cox_wt).abs() < 1e-6 && (a.wc_wt - b.wc_wt).abs() < 1e-6 && (a.ni_wt - b.ni_wt).abs() < 1e-6
}

impl MeasuredSet {
    /// Distinct compositions in file order: (name, composition).
    pub fn compositions(&self) -> Vec<(String, Composition)> {
        let mut out: Vec<(String, Composition)> = Vec::new();
        for r in &self.rows {
            if !out.iter().any(|(_, c)| same_composition(c, &r.composition)) {
                out.push((r.composition_name.clone(), r.composition));
            }
        }
        out
    }
    /// The row of a composition and property.
    pub fn find(&self, c: &Composition, p: Property) -> Option<&MeasuredRow> {
        self.rows.iter().find(|r| r.property == p && same_composition(&r.composition, c))
    }
}

struct Table {
    file: String,
    header: Vec<String>,
    records: Vec<(usize, Vec<String>)>,
}

fn read_table(text: &str, file: &str, required: &[&str], optional: &[&str]) -> Result<Table, MeasuredError> {
    let err = |line: usize, column: Option<&str>, message: String| MeasuredError {
        file: file.into(),
        line,
        column: column.map(|c| c.to_string()),
        message,
    };
    // a byte-order mark (files saved by some spreadsheet programs) is no part of the header
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    // a line ends at LF, CR LF or a lone CR (the CSV reader ends records at each), so that the
    // lines counted below are the reader's
    let text = text.replace("\r\n", "\n").replace('\r', "\n");
    // comment lines (#) are blanked, keeping the line structure, so byte offsets give lines
    let text: String = text
        .split('\n')
        .map(|l| if l.trim_start().starts_with('#') { "" } else { l })
        .collect::<Vec<_>>()
        .join("\n");
    let text = text.as_str();
    // no field of these files holds a line break: a quote left open on its line (the last line
    // too, where the reader would take it as closed by the end of the file) is an error there
    if let Some(k) = text.split('\n').position(leaves_quote_open) {
        return Err(err(k + 1, None, "not valid CSV: a quoted field is not closed on its line".into()));
    }
    let mut rdr = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .trim(csv::Trim::All)
        .from_reader(text.as_bytes());
    let mut header: Option<(usize, Vec<String>)> = None;
    let mut records = Vec::new();
    for rec in rdr.records() {
        let rec = rec.map_err(|e| {
            let line = e.position().map(|p| p.line() as usize).unwrap_or(0);
            err(line, None, format!("not valid CSV: {e}"))
        })?;
        let line = rec
            .position()
            .map(|p| {
                let b = text.as_bytes();
                let mut at = (p.byte() as usize).min(b.len());
                // a record after blank lines starts at the first of them
                while at < b.len() && (b[at] == b'\n' || b[at] == b'\r') {
                    at += 1;
                }
                b[..at].iter().filter(|&&c| c == b'\n').count() + 1
            })
            .unwrap_or(0);
        // no field of these files holds a line break: a quoted field that is not closed on its
        // line has swallowed the rows after it
        if rec.iter().any(|f| f.contains('\n')) {
            return Err(err(line, None, "not valid CSV: a quoted field is not closed on its line".into()));
        }
        let fields: Vec<String> = rec.iter().map(|s| s.to_string()).collect();
        if fields.iter().all(|f| f.is_empty()) {
            continue;
        }
        match &header {
            None => header = Some((line, fields)),
            Some((_, h)) => {
                if fields.len() != h.len() {
                    return Err(err(line, None, format!("{} fields, the header has {}", fields.len(), h.len())));
                }
                records.push((line, fields));
            }
        }
    }
    let (hline, header) = header.ok_or_else(|| err(1, None, "empty file: expected a header line".into()))?;
    for c in required {
        if !header.iter().any(|h| h == c) {
            return Err(err(hline, Some(c), format!("missing column (the header needs: {})", required.join(", "))));
        }
    }
    for (k, h) in header.iter().enumerate() {
        if header[..k].contains(h) {
            return Err(err(hline, Some(h), "column given twice".into()));
        }
        // a misspelt optional column would otherwise be dropped without a word
        if !required.contains(&h.as_str()) && !optional.contains(&h.as_str()) {
            let known: Vec<&str> = required.iter().chain(optional).copied().collect();
            return Err(err(hline, Some(h), format!("unknown column (the columns are: {})", known.join(", "))));
        }
    }
    Ok(Table {
        file: file.into(),
        header,
        records,
    })
}

impl Table {
    fn col(&self, name: &str) -> Option<usize> {
        self.header.iter().position(|h| h == name)
    }
    fn err(&self, line: usize, column: &str, message: String) -> MeasuredError {
        MeasuredError {
            file: self.file.clone(),
            line,
            column: Some(column.into()),
            message,
        }
    }
    fn get<'a>(&self, rec: &'a [String], name: &str) -> &'a str {
        self.col(name).map(|k| rec[k].as_str()).unwrap_or("")
    }
    fn num(&self, line: usize, rec: &[String], name: &str) -> Result<f64, MeasuredError> {
        let s = self.get(rec, name);
        if s.is_empty() {
            return Err(self.err(line, name, "empty, expected a number".into()));
        }
        let v: f64 = s.parse().map_err(|_| self.err(line, name, format!("`{s}` is not a number")))?;
        if !v.is_finite() {
            return Err(self.err(line, name, format!("`{s}` is not a finite number")));
        }
        Ok(v)
    }
    /// Composition and property of a record, validated.
    fn head(&self, line: usize, rec: &[String]) -> Result<(String, Composition, Property), MeasuredError> {
        let name = self.get(rec, "composition").to_string();
        if name.is_empty() {
            return Err(self.err(line, "composition", "empty composition name".into()));
        }
        let c = Composition {
            cox_wt: self.num(line, rec, "cox_wt")?,
            wc_wt: self.num(line, rec, "wc_wt")?,
            ni_wt: self.num(line, rec, "ni_wt")?,
        };
        for (f, v) in [("cox_wt", c.cox_wt), ("wc_wt", c.wc_wt), ("ni_wt", c.ni_wt)] {
            if !(0.0..=100.0).contains(&v) {
                return Err(self.err(line, f, format!("{v} is not a wt% in [0, 100]")));
            }
        }
        let sum = c.cox_wt + c.wc_wt + c.ni_wt;
        if (sum - 100.0).abs() > 1e-6 {
            return Err(self.err(
                line,
                "cox_wt",
                format!("composition {name} sums to {sum} wt% (cox_wt + wc_wt + ni_wt), not 100"),
            ));
        }
        let ps = self.get(rec, "property");
        let p = Property::parse(ps).ok_or_else(|| self.err(line, "property", format!("unknown property `{ps}` (expected trs_mpa, ucs_mpa or e_gpa)")))?;
        Ok((name, c, p))
    }
}

/// A file of a header and no data rows is an error.
fn ensure_rows(file: &str, n: usize) -> Result<(), MeasuredError> {
    if n == 0 {
        return Err(MeasuredError {
            file: file.into(),
            line: 1,
            column: None,
            message: "no data rows".into(),
        });
    }
    Ok(())
}

/// Rejects two rows of the same composition and property, one name for two compositions and two
/// names for one.
fn check_unique(file: &str, items: &[(usize, String, Composition, Property)]) -> Result<(), MeasuredError> {
    for (k, a) in items.iter().enumerate() {
        for b in &items[..k] {
            if same_composition(&a.2, &b.2) && a.3 == b.3 {
                return Err(MeasuredError {
                    file: file.into(),
                    line: a.0,
                    column: Some("property".into()),
                    message: format!("{} of {} is already given on line {}", a.3.key(), a.1, b.0),
                });
            }
            if a.1 == b.1 && !same_composition(&a.2, &b.2) {
                return Err(MeasuredError {
                    file: file.into(),
                    line: a.0,
                    column: Some("composition".into()),
                    message: format!("name {} is used on line {} for another composition", a.1, b.0),
                });
            }
            if a.1 != b.1 && same_composition(&a.2, &b.2) {
                return Err(MeasuredError {
                    file: file.into(),
                    line: a.0,
                    column: Some("composition".into()),
                    message: format!("{} is the composition named {} on line {}: give one composition one name", a.1, b.1, b.0),
                });
            }
        }
    }
    Ok(())
}

/// Parses measured CSV text (`file` names it in errors).
pub fn parse_measured(text: &str, file: &str) -> Result<MeasuredSet, MeasuredError> {
    let t = read_table(text, file, &MEASURED_COLUMNS, &MEASURED_OPTIONAL_COLUMNS)?;
    let mut rows = Vec::new();
    for (line, rec) in &t.records {
        let line = *line;
        let (name, c, p) = t.head(line, rec)?;
        let mean = t.num(line, rec, "mean")?;
        if mean <= 0.0 {
            return Err(t.err(line, "mean", format!("{mean} must be positive")));
        }
        if let Some(m) = implausible(p, mean) {
            return Err(t.err(line, "mean", m));
        }
        let std = if t.get(rec, "std").is_empty() {
            None
        } else {
            let s = t.num(line, rec, "std")?;
            if s <= 0.0 {
                return Err(t.err(line, "std", format!("{s} must be > 0 (leave it empty where the source gives none)")));
            }
            if s > mean {
                return Err(t.err(
                    line,
                    "std",
                    format!("{s} is larger than the mean {mean}: a spread above 100% is no measurement of one material (another unit?)"),
                ));
            }
            Some(s)
        };
        let specimens = match t.get(rec, "specimens") {
            "" => None,
            s => match s.parse::<u32>() {
                Ok(0) => {
                    return Err(t.err(
                        line,
                        "specimens",
                        "0: a mean needs at least one specimen (leave it empty where the source gives none)".into(),
                    ))
                }
                Ok(n) => Some(n),
                Err(_) => return Err(t.err(line, "specimens", format!("`{s}` is not a whole number"))),
            },
        };
        rows.push(MeasuredRow {
            line,
            composition_name: name,
            composition: c,
            property: p,
            mean,
            std,
            specimens,
            source: t.get(rec, "source").to_string(),
        });
    }
    ensure_rows(file, rows.len())?;
    let items: Vec<_> = rows.iter().map(|r| (r.line, r.composition_name.clone(), r.composition, r.property)).collect();
    check_unique(file, &items)?;
    Ok(MeasuredSet { file: file.into(), rows })
}

/// A CSV file's text; a file that is not UTF-8 is an error on the line of its first invalid byte.
fn read_text(path: &Path, file: &str) -> Result<String, MeasuredError> {
    let bytes = std::fs::read(path).map_err(|e| MeasuredError {
        file: file.into(),
        line: 0,
        column: None,
        message: format!("cannot read: {e}"),
    })?;
    String::from_utf8(bytes).map_err(|e| {
        let at = e.utf8_error().valid_up_to();
        let b = e.as_bytes();
        let line_start = b[..at].iter().rposition(|&c| c == b'\n').map_or(0, |k| k + 1);
        MeasuredError {
            file: file.into(),
            line: b[..at].iter().filter(|&&c| c == b'\n').count() + 1,
            column: None,
            message: format!(
                "not valid UTF-8 (byte {} of the line, 0x{:02x}): save the file as UTF-8",
                at - line_start + 1,
                b[at]
            ),
        }
    })
}

/// Loads a measured CSV file.
pub fn load_measured(path: &Path) -> Result<MeasuredSet, MeasuredError> {
    let file = path.display().to_string();
    let text = read_text(path, &file)?;
    parse_measured(&text, &file)
}

/// A published simulated value (e.g. the paper's PFC2D result) of a composition and property.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SimulatedRow {
    pub line: usize,
    pub composition_name: String,
    pub composition: Composition,
    pub property: Property,
    pub simulated: f64,
    pub source: String,
}

/// Parses a simulated-values CSV (`composition,cox_wt,wc_wt,ni_wt,property,simulated,source`).
pub fn parse_simulated(text: &str, file: &str) -> Result<Vec<SimulatedRow>, MeasuredError> {
    let t = read_table(text, file, &SIMULATED_COLUMNS, &["source"])?;
    let mut rows = Vec::new();
    for (line, rec) in &t.records {
        let line = *line;
        let (name, c, p) = t.head(line, rec)?;
        let v = t.num(line, rec, "simulated")?;
        if v <= 0.0 {
            return Err(t.err(line, "simulated", format!("{v} must be positive")));
        }
        if let Some(m) = implausible(p, v) {
            return Err(t.err(line, "simulated", m));
        }
        rows.push(SimulatedRow {
            line,
            composition_name: name,
            composition: c,
            property: p,
            simulated: v,
            source: t.get(rec, "source").to_string(),
        });
    }
    ensure_rows(file, rows.len())?;
    let items: Vec<_> = rows.iter().map(|r| (r.line, r.composition_name.clone(), r.composition, r.property)).collect();
    check_unique(file, &items)?;
    Ok(rows)
}

/// Loads a simulated-values CSV file.
pub fn load_simulated(path: &Path) -> Result<Vec<SimulatedRow>, MeasuredError> {
    let file = path.display().to_string();
    let text = read_text(path, &file)?;
    parse_simulated(&text, &file)
}

/// Parses `cox=85,wc=10,ni=5` (keys cox, wc, ni; missing ones are 0; must sum to 100).
pub fn parse_composition(s: &str) -> Result<Composition, String> {
    let mut c = Composition {
        cox_wt: 0.0,
        wc_wt: 0.0,
        ni_wt: 0.0,
    };
    let mut seen = Vec::new();
    for part in s.split(',').map(|p| p.trim()).filter(|p| !p.is_empty()) {
        let (k, v) = part
            .split_once('=')
            .ok_or_else(|| format!("`{part}`: expected key=value (cox=85,wc=10,ni=5)"))?;
        let k = k.trim().to_ascii_lowercase();
        let v: f64 = v.trim().parse().map_err(|_| format!("`{part}`: `{}` is not a number", v.trim()))?;
        if !(0.0..=100.0).contains(&v) {
            return Err(format!("`{part}`: {v} is not a wt% in [0, 100]"));
        }
        if seen.contains(&k) {
            return Err(format!("`{k}` given twice"));
        }
        match k.as_str() {
            "cox" => c.cox_wt = v,
            "wc" => c.wc_wt = v,
            "ni" => c.ni_wt = v,
            _ => return Err(format!("unknown component `{k}` (expected cox, wc, ni)")),
        }
        seen.push(k);
    }
    let sum = c.cox_wt + c.wc_wt + c.ni_wt;
    if (sum - 100.0).abs() > 1e-6 {
        return Err(format!("composition sums to {sum} wt%, not 100"));
    }
    Ok(c)
}
