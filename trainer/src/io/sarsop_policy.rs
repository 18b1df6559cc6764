//! APPL SARSOP's `.policy` files: alpha vectors, read into plume's agent-centred layout.
//!
//! APPL writes a value-function policy as XML:
//!
//! ```text
//! <?xml version='1.0' encoding='ISO-8859-1'?>
//! <Policy version="0.1" type="value" model="case.pomdp" ...>
//! <AlphaVector vectorLength="L" numObsValue="1" numVectors="N">
//! <Vector action="a" obsValue="0">v0 v1 ... v(L-1) </Vector>
//! <SparseVector action="a" obsValue="0"><Entry>k v</Entry>...</SparseVector>
//! ...
//! </AlphaVector>
//! </Policy>
//! ```
//!
//! with numbers of 6 significant digits. A `SparseVector` (written by some APPL versions) lists
//! its non-zero entries as `index value`; the others are 0. Entry `k` of a vector is solver
//! state `k` of [`pomdp_export`](super::pomdp_export): the relative position
//! `d = agent - source` with `k = (dx mod (2nx-1)) (2ny-1) + (dy mod (2ny-1))`, state 0 the
//! found state. [`read_sarsop_policy`] reorders every vector into the agent-centred layout
//! (`(nx-1 + sx-ax) (2ny-1) + (ny-1 + sy-ay)`, the value-network input of `MODEL.md`), so that
//! the value of a belief `b` over source cells with the agent at `a` is
//! `Σ_s b(s) α[(nx-1 + sx-ax)(2ny-1) + (ny-1 + sy-ay)]`. Actions keep their numbers, which in a
//! file solved from `pomdp_export` are plume's (`0 = x-1, 1 = x+1, 2 = y-1, 3 = y+1`).
//!
//! The reader is strict: any departure from the format above (a missing or extra element, a
//! count that disagrees with its header, an action outside `0..4`, a vector of the wrong
//! length, a value that is not a finite number in `f32` range) is an error naming what and
//! where, never a panic or a silently partial policy.

use crate::error::{Context, Result, bail_format, ensure_format, format_error};
use plume_runtime::case::Case;
use plume_runtime::grid::Action;
use quick_xml::events::{BytesStart, Event};
use quick_xml::{Reader, XmlVersion};

use super::pomdp_export::agent_centred_index;

/// Alpha vectors and their actions, in plume's agent-centred layout.
#[derive(Clone, Debug, PartialEq)]
pub struct AlphaVectorSet {
    /// Entries per vector: `(2nx-1)(2ny-1)`, the number of relative positions.
    pub vector_len: usize,
    /// The action of each vector (`0..4`, plume's numbering).
    pub actions: Vec<u8>,
    /// `actions.len() × vector_len` values, vector after vector, each in the agent-centred
    /// layout.
    pub vectors: Vec<f32>,
}

impl AlphaVectorSet {
    /// Number of vectors.
    pub fn len(&self) -> usize {
        self.actions.len()
    }

    /// True if there is no vector (never the case for a set read from a file).
    pub fn is_empty(&self) -> bool {
        self.actions.is_empty()
    }

    /// Vector `i`, agent-centred.
    ///
    /// # Panics
    /// If `i >= self.len()`.
    pub fn vector(&self, i: usize) -> &[f32] {
        &self.vectors[i * self.vector_len..(i + 1) * self.vector_len]
    }
}

/// Reads an APPL `.policy` document for `case` (see the module docs).
pub fn read_sarsop_policy(xml: &str, case: &Case) -> Result<AlphaVectorSet> {
    let grid = case.grid();
    let expected_len = grid.offsets();
    let mut parser = PolicyParser {
        reader: Reader::from_str(xml),
    };

    let policy = parser.root()?;
    if let Some(kind) = attribute(&policy, "type")?
        && kind != "value"
    {
        bail_format!(
            "<Policy type=\"{kind}\">: only value-function policies (type=\"value\") are read"
        );
    }

    let (header, header_is_empty) = parser.alpha_vector_header()?;
    let vector_len: usize = required_number(&header, "AlphaVector", "vectorLength")?;
    let declared: usize = required_number(&header, "AlphaVector", "numVectors")?;
    if let Some(obs_values) = attribute(&header, "numObsValue")? {
        // More than one observed-state value is a MOMDP with fully observed variables, which
        // the olfactory-search POMDP does not have.
        ensure_format!(
            obs_values == "1",
            "<AlphaVector numObsValue=\"{obs_values}\">: expected 1 (no observed state variables)"
        );
    }
    ensure_format!(
        vector_len == expected_len,
        "<AlphaVector vectorLength=\"{vector_len}\">: the case has {expected_len} relative \
         positions ((2nx-1)(2ny-1) for a {}x{} grid)",
        grid.nx(),
        grid.ny()
    );

    // Where each solver state lands in the agent-centred layout, computed once.
    let destination: Vec<usize> = (0..vector_len)
        .map(|state| agent_centred_index(grid, state))
        .collect();

    let mut actions = Vec::new();
    let mut vectors = Vec::new();
    if !header_is_empty {
        while let Some((element, is_empty)) = parser.next_vector()? {
            let what = format!("<{}> number {}", element.name().into_inner(), actions.len());
            let (action, solver_values) = parser
                .vector(&element, is_empty, vector_len)
                .with_context(|| what.clone())?;
            let base = vectors.len();
            vectors.resize(base + vector_len, 0.0f32);
            for (state, value) in solver_values.into_iter().enumerate() {
                vectors[base + destination[state]] = value;
            }
            actions.push(action);
        }
    }
    parser.finish()?;

    ensure_format!(
        actions.len() == declared,
        "<AlphaVector numVectors=\"{declared}\"> but {} vectors follow",
        actions.len()
    );
    ensure_format!(!actions.is_empty(), "the policy holds no alpha vector");
    Ok(AlphaVectorSet {
        vector_len,
        actions,
        vectors,
    })
}

/// The value of attribute `key` of `element`, if present.
fn attribute(element: &BytesStart<'_>, key: &str) -> Result<Option<String>> {
    for attr in element.attributes() {
        let attr = attr
            .with_context(|| format!("malformed attribute in <{}>", element.name().into_inner()))?;
        if attr.key.into_inner() == key {
            let value = attr
                .normalized_value(XmlVersion::Implicit1_0)
                .with_context(|| format!("attribute {key}"))?;
            return Ok(Some(value.trim().to_owned()));
        }
    }
    Ok(None)
}

/// The required numeric attribute `key` of `element` (called `name` in messages).
fn required_number<N: std::str::FromStr>(
    element: &BytesStart<'_>,
    name: &str,
    key: &str,
) -> Result<N> {
    let value =
        attribute(element, key)?.ok_or_else(|| format_error!("<{name}> has no attribute {key}"))?;
    value.parse().map_err(|_| {
        format_error!("<{name} {key}=\"{value}\">: not a non-negative integer in range")
    })
}

/// A vector value: a decimal number that is finite in `f32`.
fn parse_value(token: &str) -> Result<f32> {
    let value: f64 = token
        .parse()
        .map_err(|_| format_error!("value {token:?} is not a number"))?;
    let narrowed = value as f32;
    ensure_format!(
        value.is_finite() && narrowed.is_finite(),
        "value {token:?} is not a finite f32"
    );
    Ok(narrowed)
}

/// The `vector_len` whitespace-separated values of a dense `<Vector>`.
fn dense_values(text: &str, vector_len: usize) -> Result<Vec<f32>> {
    let values = text
        .split_ascii_whitespace()
        .map(parse_value)
        .collect::<Result<Vec<f32>>>()?;
    ensure_format!(
        values.len() == vector_len,
        "{} values, vectorLength is {vector_len}",
        values.len()
    );
    Ok(values)
}

/// A dense vector from the `index value` texts of a `<SparseVector>`'s entries.
fn sparse_values(entries: &[String], vector_len: usize) -> Result<Vec<f32>> {
    let mut values = vec![0.0f32; vector_len];
    let mut seen = vec![false; vector_len];
    for (number, entry) in entries.iter().enumerate() {
        let mut tokens = entry.split_ascii_whitespace();
        let (Some(index), Some(value), None) = (tokens.next(), tokens.next(), tokens.next()) else {
            bail_format!("<Entry> number {number} is {entry:?}, not \"index value\"");
        };
        let index: usize = index.parse().map_err(|_| {
            format_error!("<Entry> number {number}: index {index:?} is not an integer")
        })?;
        ensure_format!(
            index < vector_len,
            "<Entry> number {number}: index {index} past vectorLength {vector_len}"
        );
        ensure_format!(
            !seen[index],
            "<Entry> number {number}: index {index} given twice"
        );
        seen[index] = true;
        values[index] = parse_value(value).with_context(|| format!("<Entry> number {number}"))?;
    }
    Ok(values)
}

/// Walks the event stream of a `.policy` document, one structural level at a time.
struct PolicyParser<'a> {
    reader: Reader<&'a [u8]>,
}

impl<'a> PolicyParser<'a> {
    fn next(&mut self) -> Result<Event<'a>> {
        self.reader
            .read_event()
            .with_context(|| format!("malformed XML at byte {}", self.reader.error_position()))
    }

    /// The next event that carries structure: skips comments, processing instructions,
    /// declarations and whitespace; text that is not whitespace is an error.
    fn next_structural(&mut self, context: &str) -> Result<Event<'a>> {
        loop {
            match self.next()? {
                Event::Comment(_) | Event::PI(_) | Event::Decl(_) | Event::DocType(_) => {}
                Event::Text(text) if text.xml10_content().trim().is_empty() => {}
                Event::Text(text) => bail_format!(
                    "unexpected text {:?} {context}",
                    text.xml10_content().trim()
                ),
                Event::CData(_) | Event::GeneralRef(_) => {
                    bail_format!("unexpected character data {context}")
                }
                other => return Ok(other),
            }
        }
    }

    /// The `<Policy>` root element.
    fn root(&mut self) -> Result<BytesStart<'a>> {
        match self.next_structural("before <Policy>")? {
            Event::Start(e) if e.name().into_inner() == "Policy" => Ok(e),
            Event::Empty(e) if e.name().into_inner() == "Policy" => {
                bail_format!("<Policy> is empty: no <AlphaVector>")
            }
            Event::Start(e) | Event::Empty(e) => bail_format!(
                "the root element is <{}>, not <Policy>",
                e.name().into_inner()
            ),
            Event::Eof => bail_format!("no <Policy> element: empty document"),
            other => bail_format!("unexpected {other:?} before <Policy>"),
        }
    }

    /// The `<AlphaVector>` header inside `<Policy>`, and whether it was written empty.
    fn alpha_vector_header(&mut self) -> Result<(BytesStart<'a>, bool)> {
        match self.next_structural("in <Policy>")? {
            Event::Start(e) if e.name().into_inner() == "AlphaVector" => Ok((e, false)),
            Event::Empty(e) if e.name().into_inner() == "AlphaVector" => Ok((e, true)),
            Event::Start(e) | Event::Empty(e) => bail_format!(
                "unexpected <{}> in <Policy>, expected <AlphaVector>",
                e.name().into_inner()
            ),
            Event::End(_) => bail_format!("<Policy> holds no <AlphaVector>"),
            Event::Eof => bail_format!("the document ends inside <Policy>"),
            other => bail_format!("unexpected {other:?} in <Policy>"),
        }
    }

    /// The next `<Vector>` or `<SparseVector>` start tag (and whether it is an empty element),
    /// or `None` at `</AlphaVector>`.
    fn next_vector(&mut self) -> Result<Option<(BytesStart<'a>, bool)>> {
        match self.next_structural("in <AlphaVector>")? {
            Event::Start(e) | Event::Empty(e)
                if !matches!(e.name().into_inner(), "Vector" | "SparseVector") =>
            {
                bail_format!(
                    "unexpected <{}> in <AlphaVector>, expected <Vector> or <SparseVector>",
                    e.name().into_inner()
                )
            }
            Event::Start(e) => Ok(Some((e, false))),
            Event::Empty(e) => Ok(Some((e, true))),
            Event::End(_) => Ok(None),
            Event::Eof => bail_format!("the document ends inside <AlphaVector>"),
            other => bail_format!("unexpected {other:?} in <AlphaVector>"),
        }
    }

    /// The action and the solver-ordered values of a vector whose start tag is `element`.
    fn vector(
        &mut self,
        element: &BytesStart<'_>,
        is_empty: bool,
        vector_len: usize,
    ) -> Result<(u8, Vec<f32>)> {
        let name = element.name().into_inner().to_owned();
        let action: u8 = required_number(element, &name, "action")?;
        ensure_format!(
            Action::from_index(action).is_some(),
            "action {action} is not one of plume's 4 moves (0..4)"
        );
        let obs_value: usize = required_number(element, &name, "obsValue")?;
        ensure_format!(
            obs_value == 0,
            "obsValue {obs_value}, but the policy has a single observed-state value, 0"
        );
        let values = if name == "Vector" {
            let text = if is_empty {
                String::new()
            } else {
                self.text_until_end("Vector")?
            };
            dense_values(&text, vector_len)?
        } else {
            let mut entries = Vec::new();
            if !is_empty {
                while let Some(entry) = self.next_entry()? {
                    entries.push(entry);
                }
            }
            sparse_values(&entries, vector_len)?
        };
        Ok((action, values))
    }

    /// The text of the element `name` just opened, up to its end tag; no child elements.
    fn text_until_end(&mut self, name: &str) -> Result<String> {
        let mut text = String::new();
        loop {
            match self.next()? {
                Event::Text(t) => text.push_str(&t.xml10_content()),
                Event::CData(c) => text.push_str(&c.xml10_content()),
                Event::Comment(_) | Event::PI(_) => {}
                // End names are checked by the reader: this is `</name>`.
                Event::End(_) => return Ok(text),
                Event::Start(e) | Event::Empty(e) => {
                    bail_format!("unexpected <{}> inside <{name}>", e.name().into_inner())
                }
                Event::GeneralRef(r) => bail_format!("entity reference &{}; inside <{name}>", &*r),
                Event::Eof => bail_format!("the document ends inside <{name}>"),
                other => bail_format!("unexpected {other:?} inside <{name}>"),
            }
        }
    }

    /// The text of the next `<Entry>` of a `<SparseVector>`, or `None` at its end tag.
    fn next_entry(&mut self) -> Result<Option<String>> {
        match self.next_structural("in <SparseVector>")? {
            Event::Start(e) if e.name().into_inner() == "Entry" => {
                self.text_until_end("Entry").map(Some)
            }
            Event::Empty(e) if e.name().into_inner() == "Entry" => {
                bail_format!("empty <Entry/>: expected \"index value\"")
            }
            Event::Start(e) | Event::Empty(e) => bail_format!(
                "unexpected <{}> in <SparseVector>, expected <Entry>",
                e.name().into_inner()
            ),
            Event::End(_) => Ok(None),
            Event::Eof => bail_format!("the document ends inside <SparseVector>"),
            other => bail_format!("unexpected {other:?} in <SparseVector>"),
        }
    }

    /// After `</AlphaVector>`: `</Policy>`, then nothing but whitespace and comments.
    fn finish(&mut self) -> Result<()> {
        match self.next_structural("after </AlphaVector>")? {
            Event::End(_) => {}
            Event::Start(e) | Event::Empty(e) => bail_format!(
                "unexpected <{}> after </AlphaVector>: a policy holds one <AlphaVector>",
                e.name().into_inner()
            ),
            Event::Eof => bail_format!("the document ends inside <Policy>"),
            other => bail_format!("unexpected {other:?} after </AlphaVector>"),
        }
        match self.next_structural("after </Policy>")? {
            Event::Eof => Ok(()),
            Event::Start(e) | Event::Empty(e) => {
                bail_format!("unexpected <{}> after </Policy>", e.name().into_inner())
            }
            other => bail_format!("unexpected {other:?} after </Policy>"),
        }
    }
}
