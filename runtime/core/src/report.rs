//! Reports of recorded runs: figures as data, and a summary table.
//!
//! A system's report code (for example `actors::h2arm::figures`) reads a recording
//! ([`crate::record::read`]) and returns a [`Report`]; `runtime report` draws its figures as PNG
//! and SVG and writes its table as Markdown and CSV. Keeping figures as plain data keeps the
//! systems free of any plotting library and makes reports testable.

/// One line (or point set) of a figure.
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    /// Legend entry.
    pub label: String,
    /// (x, y) points in order.
    pub points: Vec<(f64, f64)>,
}

/// How a figure's series are drawn.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Style {
    /// Lines through the points.
    Lines,
    /// Lines with a marker at every point.
    LinesAndPoints,
}

/// One figure.
#[derive(Clone, Debug, PartialEq)]
pub struct Figure {
    /// File stem (`error_norm` → `error_norm.png`, `error_norm.svg`).
    pub name: String,
    /// Title above the plot.
    pub title: String,
    /// Horizontal axis label.
    pub x_label: String,
    /// Vertical axis label.
    pub y_label: String,
    /// The data.
    pub series: Vec<Series>,
    /// How to draw it.
    pub style: Style,
    /// Equal scales on both axes (trajectories).
    pub equal_axes: bool,
}

/// A table of strings.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Table {
    /// Column names.
    pub header: Vec<String>,
    /// Rows, as wide as the header.
    pub rows: Vec<Vec<String>>,
}

impl Table {
    /// The table as GitHub Markdown.
    pub fn markdown(&self) -> String {
        let mut s = format!("| {} |\n", self.header.join(" | "));
        s += &format!("|{}\n", "---|".repeat(self.header.len()));
        for r in &self.rows {
            s += &format!("| {} |\n", r.join(" | "));
        }
        s
    }

    /// The table as CSV (fields with commas or quotes are quoted).
    pub fn csv(&self) -> String {
        let field = |f: &String| {
            if f.contains([',', '"', '\n']) {
                format!("\"{}\"", f.replace('"', "\"\""))
            } else {
                f.clone()
            }
        };
        let line = |r: &Vec<String>| r.iter().map(field).collect::<Vec<_>>().join(",") + "\n";
        std::iter::once(&self.header)
            .chain(&self.rows)
            .map(line)
            .collect()
    }
}

/// What `runtime report` writes for one run.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Report {
    /// Heading of the summary.
    pub title: String,
    /// The figures.
    pub figures: Vec<Figure>,
    /// The summary table.
    pub table: Table,
    /// Notes printed under the table.
    pub notes: Vec<String>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tables_render_as_markdown_and_quoted_csv() {
        let t = Table {
            header: vec!["a".into(), "b".into()],
            rows: vec![vec!["1".into(), "x, \"y\"".into()]],
        };
        assert_eq!(t.markdown(), "| a | b |\n|---|---|\n| 1 | x, \"y\" |\n");
        assert_eq!(t.csv(), "a,b\n1,\"x, \"\"y\"\"\"\n");
    }
}
