//! Finding things in the scenario text: byte offsets to line and column, a byte offset to the key
//! path it lies under, and a key path back to its line. The toml crate reports spans (byte
//! ranges) for its errors; people read lines and field names.

use toml::Spanned;
use toml::de::{DeTable, DeValue};

/// Line and column (both from 1; the column counts characters, not bytes) of a byte offset.
pub(super) fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let mut at = offset.min(text.len());
    // A span from the parser always falls on a character boundary; be safe anyway.
    while !text.is_char_boundary(at) {
        at -= 1;
    }
    let before = &text[..at];
    let line = before.matches('\n').count() + 1;
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    let column = before[line_start..].chars().count() + 1;
    (line, column)
}

/// One step of a key path: a table key or an array index.
#[derive(Debug, Clone, PartialEq)]
enum Step {
    Key(String),
    Index(usize),
}

/// Splits `mpc.weights.position` or `route.waypoints[2].altitude_m` into steps.
fn parse_path(path: &str) -> Vec<Step> {
    let mut steps = Vec::new();
    for part in path.split('.') {
        let (key, mut rest) = match part.find('[') {
            Some(i) => (&part[..i], &part[i..]),
            None => (part, ""),
        };
        if !key.is_empty() {
            steps.push(Step::Key(key.to_string()));
        }
        while let Some(stripped) = rest.strip_prefix('[') {
            let Some(end) = stripped.find(']') else {
                break;
            };
            if let Ok(i) = stripped[..end].parse() {
                steps.push(Step::Index(i));
            }
            rest = &stripped[end + 1..];
        }
    }
    steps
}

fn render(steps: &[Step]) -> String {
    let mut out = String::new();
    for step in steps {
        match step {
            Step::Key(k) => {
                if !out.is_empty() {
                    out.push('.');
                }
                // As TOML would write it: a key that is not bare (`""`, `"a.b"`) in quotes.
                let bare = !k.is_empty()
                    && k.chars()
                        .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
                if bare {
                    out.push_str(k);
                } else {
                    out.push_str(&format!("{k:?}"));
                }
            }
            Step::Index(i) => out.push_str(&format!("[{i}]")),
        }
    }
    out
}

/// The scenario text with its parsed, spanned tree. Where the text is not TOML, the tree is what
/// the parser recovers around the broken parts, so that a syntax error inside a key or value that
/// did parse (`horizon = 2x0`, an unterminated string) can still name it.
pub(super) struct Locator<'a> {
    text: &'a str,
    root: Spanned<DeTable<'a>>,
}

impl<'a> Locator<'a> {
    pub(super) fn new(text: &'a str) -> Self {
        Self {
            text,
            root: DeTable::parse_recoverable(text).0,
        }
    }

    /// The key path of the innermost key or value whose span holds `offset`, e.g.
    /// `mpc.weights.position`; `None` outside every key.
    pub(super) fn path_at(&self, offset: usize) -> Option<String> {
        let mut steps = Vec::new();
        if search_table(self.root.get_ref(), offset, &mut steps) {
            Some(render(&steps))
        } else {
            None
        }
    }

    /// The line of the key (or array element) a path names. Where the path goes deeper than the
    /// file (a key left to its default), the line of the deepest part that is there.
    pub(super) fn line_of(&self, path: &str) -> Option<usize> {
        let mut table = Some(self.root.get_ref());
        let mut array: Option<&[Spanned<DeValue<'a>>]> = None;
        let mut found: Option<usize> = None;
        for step in parse_path(path) {
            let value = match (&step, table, array) {
                (Step::Key(k), Some(t), _) => {
                    let Some((key, value)) = t.iter().find(|(key, _)| key.get_ref() == k) else {
                        break;
                    };
                    found = Some(key.span().start);
                    value
                }
                (Step::Index(i), _, Some(a)) => {
                    let Some(value) = a.get(*i) else {
                        break;
                    };
                    found = Some(value.span().start);
                    value
                }
                _ => break,
            };
            table = None;
            array = None;
            match value.get_ref() {
                DeValue::Table(t) => table = Some(t),
                DeValue::Array(a) => array = Some(a),
                _ => {}
            }
        }
        found.map(|offset| line_col(self.text, offset).0)
    }
}

fn contains(span: &std::ops::Range<usize>, offset: usize) -> bool {
    span.contains(&offset) || (span.is_empty() && span.start == offset)
}

/// Depth-first search for the deepest key under which `offset` lies, pushing its steps. A table's
/// own span is not trusted to cover its body (a `[header]` table's span is its header), so every
/// child is searched.
fn search_table(table: &DeTable<'_>, offset: usize, steps: &mut Vec<Step>) -> bool {
    for (key, value) in table.iter() {
        // A key with an empty span is no key of the text: the parser's stand-in, in a tree it
        // recovered, for one that is missing (`= 1`).
        if key.span().is_empty() {
            continue;
        }
        steps.push(Step::Key(key.get_ref().to_string()));
        if search_value(value, offset, steps) || contains(&key.span(), offset) {
            return true;
        }
        steps.pop();
    }
    false
}

fn search_value(value: &Spanned<DeValue<'_>>, offset: usize, steps: &mut Vec<Step>) -> bool {
    match value.get_ref() {
        DeValue::Table(t) => search_table(t, offset, steps) || contains(&value.span(), offset),
        DeValue::Array(a) => {
            for (i, item) in a.iter().enumerate() {
                steps.push(Step::Index(i));
                if search_value(item, offset, steps) {
                    return true;
                }
                steps.pop();
            }
            contains(&value.span(), offset)
        }
        _ => contains(&value.span(), offset),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DOC: &str = "name = \"x\"\n[mpc]\nhorizon = 3\n[mpc.weights]\nposition = 1.0\n\
                       [[formation.events]]\nat_s = 1\n[[formation.events]]\nat_s = 2\n\
                       [route]\nwaypoints = [ {x = 1}, {x = 2} ]\n";

    #[test]
    fn offsets_become_lines_and_columns() {
        let text = "ab\ncdé\n\nx";
        assert_eq!(line_col(text, 0), (1, 1));
        assert_eq!(line_col(text, 4), (2, 2));
        // The 'é' takes two bytes but one column; an offset inside it rounds down.
        assert_eq!(line_col(text, 8), (3, 1));
        assert_eq!(line_col(text, 6), (2, 3));
        assert_eq!(line_col(text, 9), (4, 1));
        assert_eq!(line_col(text, 1000), (4, 2));
    }

    #[test]
    fn paths_are_found_from_offsets_and_lines_from_paths() {
        let loc = Locator::new(DOC);
        let at = |needle: &str| DOC.find(needle).unwrap();
        assert_eq!(
            loc.path_at(at("1.0")).as_deref(),
            Some("mpc.weights.position")
        );
        assert_eq!(loc.path_at(at("horizon")).as_deref(), Some("mpc.horizon"));
        assert_eq!(
            loc.path_at(at("2}")).as_deref(),
            Some("route.waypoints[1].x")
        );
        assert_eq!(
            loc.path_at(at("at_s = 2")).as_deref(),
            Some("formation.events[1].at_s")
        );
        assert_eq!(loc.path_at(0).as_deref(), Some("name"));
        assert_eq!(loc.line_of("name"), Some(1));
        assert_eq!(loc.line_of("mpc.horizon"), Some(3));
        assert_eq!(loc.line_of("mpc.weights.position"), Some(5));
        assert_eq!(loc.line_of("formation.events[1].at_s"), Some(9));
        assert_eq!(loc.line_of("formation.events[1]"), Some(8));
        assert_eq!(loc.line_of("route.waypoints[1].x"), Some(11));
        // A key left out points at the deepest part present; nothing at all gives none.
        assert_eq!(loc.line_of("mpc.compute_delay_s"), Some(2));
        assert_eq!(loc.line_of("wind.seed"), None);
        assert_eq!(Locator::new("[broken").line_of("name"), None);
    }

    #[test]
    fn paths_round_trip_through_their_text_form() {
        let p = "route.waypoints[2].altitude_m";
        assert_eq!(render(&parse_path(p)), p);
        assert_eq!(render(&parse_path("a[1][2].b")), "a[1][2].b");
        let odd = [
            Step::Key("a.b".into()),
            Step::Key(String::new()),
            Step::Index(1),
        ];
        assert_eq!(render(&odd), "\"a.b\".\"\"[1]");
    }

    #[test]
    fn a_recovered_tree_names_keys_around_syntax_errors_but_not_missing_ones() {
        let text = "[mpc]\nhorizon = 2x0\n= [1, =]\n";
        let loc = Locator::new(text);
        assert_eq!(
            loc.path_at(text.find("2x0").unwrap()).as_deref(),
            Some("mpc.horizon")
        );
        // The key left out is the parser's stand-in, with an empty span: nothing to name.
        assert_eq!(loc.path_at(text.find("[1").unwrap()), None);
        assert_eq!(Locator::new("\"\" = 1").path_at(0).as_deref(), Some("\"\""));
    }
}
