//! The registry of every config section ([`sections`]) and the generator of `docs/config.md`'s
//! parameter tables from it ([`render_docs`]). The declarations themselves live beside each
//! section; the mechanism (the [`Param`](super::params::Param) type and the range checker) is [`super::params`].

use super::params::{END_MARKER, Section, marker, table};

/// `doc` with the table between each `<!-- params: id -->` and the next `<!-- /params -->`
/// regenerated from [`sections`]. An unknown id is an error, as is a section without a table.
pub fn render_docs(doc: &str) -> Result<String, String> {
    let all = sections();
    let mut out = String::with_capacity(doc.len());
    let mut rest = doc;
    let mut seen = Vec::new();
    while let Some(start) = rest.find("<!-- params: ") {
        let open_end = rest[start..]
            .find("-->")
            .map(|i| start + i + 3)
            .ok_or("unterminated params marker")?;
        let id = rest[start + "<!-- params: ".len()..open_end - 3].trim();
        let s = all
            .iter()
            .find(|s| s.id == id)
            .ok_or_else(|| format!("docs name an unknown section `{id}`"))?;
        let close = rest[open_end..]
            .find(END_MARKER)
            .map(|i| open_end + i)
            .ok_or_else(|| format!("no {END_MARKER} after {}", marker(id)))?;
        out.push_str(&rest[..open_end]);
        out.push('\n');
        out.push_str(&table(s));
        out.push_str(END_MARKER);
        rest = &rest[close + END_MARKER.len()..];
        seen.push(id.to_string());
    }
    out.push_str(rest);
    for s in &all {
        if !seen.iter().any(|id| id == s.id) {
            return Err(format!("docs have no table for section `{}`", s.id));
        }
    }
    Ok(out)
}

/// Every section of every config file.
pub fn sections() -> Vec<Section> {
    let mut all = Vec::new();
    all.extend_from_slice(super::observers::SECTIONS);
    all.extend_from_slice(super::models::SECTIONS);
    all.extend_from_slice(super::closed_loop::SECTIONS);
    all.extend_from_slice(super::reference::SECTIONS);
    all.extend_from_slice(super::realtime::SECTIONS);
    all.extend_from_slice(super::runtime::SECTIONS);
    all.extend_from_slice(super::record::SECTIONS);
    all.extend_from_slice(super::schedule::SECTIONS);
    all.extend_from_slice(super::bridge::SECTIONS);
    all.extend_from_slice(super::manipulator::SECTIONS);
    all
}
