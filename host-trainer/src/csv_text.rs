//! The CSV text of the files host-trainer writes: a header and serde rows through the `csv`
//! crate ([`to_string`], [`to_string_unquoted`]), and the number and text forms those files
//! have always used ([`Shortest`], [`Plain`], [`Fixed`], [`Quoted`]).
//!
//! Why the number forms: `csv` writes an `f64` with `ryu`, whose text differs from Rust's for
//! some values (`1.0` where `{}` writes `1`; `0.00002` where `{:?}` writes `2e-5`). The files
//! keep their text, so each float column names the form it is written in.

use std::fmt;

use serde::{Serialize, Serializer};

/// An `f64` as `{:?}`: the shortest text that parses back to the same value (`1.0`, `2e-5`).
#[derive(Debug, Clone, Copy)]
pub struct Shortest(pub f64);

/// An `f64` or `f32` as `{}` (`1`, `0.00002`).
#[derive(Debug, Clone, Copy)]
pub struct Plain<T>(pub T);

/// An `f64` with `N` decimals (`{:.N}`).
#[derive(Debug, Clone, Copy)]
pub struct Fixed<const N: usize>(pub f64);

/// Text written between double quotes whatever it holds (columns the files have always
/// quoted; written with [`to_string_unquoted`], the caller keeps double quotes out of it).
#[derive(Debug, Clone, Copy)]
pub struct Quoted<T>(pub T);

impl Serialize for Shortest {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(&format_args!("{:?}", self.0))
    }
}

impl<T: fmt::Display> Serialize for Plain<T> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(&self.0)
    }
}

impl<const N: usize> Serialize for Fixed<N> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(&format_args!("{:.*}", N, self.0))
    }
}

impl<T: fmt::Display> Serialize for Quoted<T> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(&format_args!("\"{}\"", self.0))
    }
}

/// `header` and one record per row, fields quoted where they need it (none of the files'
/// fields do: names, keys and numbers).
pub fn to_string<R: Serialize>(
    header: impl IntoIterator<Item = impl AsRef<[u8]>>,
    rows: impl IntoIterator<Item = R>,
) -> String {
    write(csv::WriterBuilder::new(), header, rows)
}

/// [`to_string`] with no quoting by the writer: for files whose free-text columns are
/// [`Quoted`] (always quoted, as they have been; `csv` would quote only those holding a comma).
/// Their other columns are names, keys and numbers, which hold no comma, quote or newline.
pub fn to_string_unquoted<R: Serialize>(
    header: impl IntoIterator<Item = impl AsRef<[u8]>>,
    rows: impl IntoIterator<Item = R>,
) -> String {
    let mut b = csv::WriterBuilder::new();
    b.quote_style(csv::QuoteStyle::Never);
    write(b, header, rows)
}

fn write<R: Serialize>(
    mut builder: csv::WriterBuilder,
    header: impl IntoIterator<Item = impl AsRef<[u8]>>,
    rows: impl IntoIterator<Item = R>,
) -> String {
    // The header is written by hand: some files have a column per configured step or edit,
    // and a file with no rows still has its header.
    let mut w = builder.has_headers(false).from_writer(Vec::new());
    // Into memory, with rows of scalars and flat sequences: nothing here can fail but a row
    // type csv cannot write, which is a bug of this crate.
    w.write_record(header).expect("a CSV header into memory");
    for r in rows {
        w.serialize(r).expect("a CSV row of scalars into memory");
    }
    let bytes = w.into_inner().expect("CSV into memory");
    String::from_utf8(bytes).expect("CSV of UTF-8 fields")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Serialize)]
    struct Row<'a> {
        name: &'a str,
        shortest: Shortest,
        plain: Plain<f64>,
        fixed: Option<Fixed<4>>,
        per_step: Vec<Option<Fixed<2>>>,
        flag: bool,
    }

    #[test]
    fn the_forms_are_rusts_own_text() {
        for v in [1.0, 2e-5, 0.1 + 0.2, -0.0, 1e21, f64::NAN] {
            let row = Row {
                name: "door",
                shortest: Shortest(v),
                plain: Plain(v),
                fixed: Some(Fixed(v)),
                per_step: vec![None, Some(Fixed(v))],
                flag: true,
            };
            let header = ["name", "shortest", "plain", "fixed", "t1", "t2", "flag"];
            let want = format!("{}\ndoor,{v:?},{v},{v:.4},,{v:.2},true\n", header.join(","));
            assert_eq!(to_string(header, [row]), want);
        }
        assert_eq!(to_string(["a", "b"], Vec::<Shortest>::new()), "a,b\n");
        let q = to_string_unquoted(["x", "n"], [(Quoted("a, b"), 1), (Quoted("c"), 2)]);
        assert_eq!(q, "x,n\n\"a, b\",1\n\"c\",2\n");
    }
}
