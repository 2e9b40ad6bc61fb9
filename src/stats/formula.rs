//! The formula family of the model: `y ~ 1 + A + B + ... + (1 | G)`.
//!
//! Grammar (a subset of R / patsy, so the same text fits statsmodels):
//! - left of `~`: the response column (numeric);
//! - right of `~`, terms separated by `+`:
//!   - `1`: the intercept (always included; `0` / `-1` are refused, since
//!     treatment coding here assumes an intercept);
//!   - `A`: a column; numeric covariate if every value parses as a finite
//!     number, otherwise categorical (as patsy treats a numeric vs a text
//!     column);
//!   - `C(A)`: column A as categorical whatever its values;
//!   - `C(A, Treatment('x'))` (or `Treatment("x")`, `Treatment(reference='x')`):
//!     categorical with reference level `x`;
//!   - `(1 | G)`: the random intercept per level of column G; exactly one.
//!
//! Categorical terms use treatment coding: the reference level is the first
//! level in sorted order (numeric order when every level is a number,
//! otherwise byte order of the text, as patsy does) unless overridden; each
//! other level gets a 0/1 column named `TERM[T.level]`, TERM being the term's
//! text as written. Interactions (`A:B`, `A*B`), transforms and random
//! slopes are not supported and are refused with [`LmmError::Formula`].

use super::error::LmmError;

/// How a fixed-effect term enters the design.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum TermKind {
    /// Categorical if the column is not all numbers, numeric otherwise.
    Auto,
    /// Categorical, with an optional reference level (None: first sorted).
    Categorical { reference: Option<String> },
}

/// One fixed-effect term other than the intercept.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FixedTerm {
    /// The term as written (trimmed), used to name design columns.
    pub label: String,
    /// The data column.
    pub column: String,
    /// Coding.
    pub kind: TermKind,
}

/// A parsed formula.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Formula {
    /// The response column.
    pub response: String,
    /// Fixed-effect terms after the intercept, in the order written.
    pub fixed: Vec<FixedTerm>,
    /// The random-intercept grouping column.
    pub grouping: String,
}

fn is_identifier(s: &str) -> bool {
    let mut chars = s.chars();
    match chars.next() {
        Some(c) if c.is_alphabetic() || c == '_' => {}
        _ => return false,
    }
    chars.all(|c| c.is_alphanumeric() || c == '_' || c == '.')
}

/// Splits at `sep` where parentheses are balanced and outside quotes.
fn split_top_level(s: &str, sep: char) -> Option<Vec<&str>> {
    let mut parts = Vec::new();
    let mut depth: i32 = 0;
    let mut quote: Option<char> = None;
    let mut start = 0;
    for (i, c) in s.char_indices() {
        match quote {
            Some(q) if c == q => quote = None,
            Some(_) => {}
            None => match c {
                '\'' | '"' => quote = Some(c),
                '(' => depth += 1,
                ')' => {
                    depth -= 1;
                    if depth < 0 {
                        return None;
                    }
                }
                _ if c == sep && depth == 0 => {
                    parts.push(&s[start..i]);
                    start = i + c.len_utf8();
                }
                _ => {}
            },
        }
    }
    if depth != 0 || quote.is_some() {
        return None;
    }
    parts.push(&s[start..]);
    Some(parts)
}

/// Parses a quoted string literal `'x'` or `"x"` (the whole input).
fn parse_quoted(s: &str) -> Option<String> {
    let s = s.trim();
    let q = s.chars().next()?;
    if (q == '\'' || q == '"') && s.len() >= 2 && s.ends_with(q) {
        let inner = &s[1..s.len() - 1];
        if !inner.contains(q) {
            return Some(inner.to_string());
        }
    }
    None
}

/// Parses `Treatment('x')`, `Treatment("x")` or `Treatment(reference='x')`.
fn parse_treatment(s: &str) -> Option<String> {
    let inner = s
        .trim()
        .strip_prefix("Treatment")?
        .trim_start()
        .strip_prefix('(')?
        .strip_suffix(')')?;
    let inner = inner.trim();
    let value = match inner.strip_prefix("reference") {
        Some(rest) => rest.trim_start().strip_prefix('=')?,
        None => inner,
    };
    parse_quoted(value)
}

impl Formula {
    /// Parses `y ~ 1 + A + C(B, Treatment('x')) + (1 | G)`.
    pub fn parse(formula: &str) -> Result<Formula, LmmError> {
        let fail = |reason: &str| LmmError::Formula {
            formula: formula.to_string(),
            reason: reason.to_string(),
        };
        let (lhs, rhs) = formula
            .split_once('~')
            .ok_or_else(|| fail("no '~' between response and terms"))?;
        if rhs.contains('~') {
            return Err(fail("more than one '~'"));
        }
        let response = lhs.trim();
        if !is_identifier(response) {
            return Err(fail("the response must be a single column name"));
        }
        let terms =
            split_top_level(rhs, '+').ok_or_else(|| fail("unbalanced parentheses or quotes"))?;
        let mut fixed: Vec<FixedTerm> = Vec::new();
        let mut grouping: Option<String> = None;
        for raw in terms {
            let term = raw.trim();
            if term.is_empty() {
                return Err(fail("empty term (doubled or trailing '+')"));
            }
            if term == "1" {
                continue;
            }
            if term == "0" || term.starts_with('-') {
                return Err(fail("removing the intercept is not supported"));
            }
            if let Some(inner) = term.strip_prefix('(').and_then(|t| t.strip_suffix(')')) {
                let (left, right) = inner.split_once('|').ok_or_else(|| {
                    fail("a parenthesised term must be a random intercept (1 | G)")
                })?;
                if left.trim() != "1" {
                    return Err(fail(
                        "only random intercepts (1 | G) are supported, not random slopes",
                    ));
                }
                let group = right.trim();
                if !is_identifier(group) {
                    return Err(fail("the grouping of (1 | G) must be a single column name"));
                }
                if grouping.is_some() {
                    return Err(fail("only one random-intercept term is supported"));
                }
                grouping = Some(group.to_string());
                continue;
            }
            let parsed = if is_identifier(term) {
                FixedTerm {
                    label: term.to_string(),
                    column: term.to_string(),
                    kind: TermKind::Auto,
                }
            } else if let Some(inner) = term.strip_prefix("C(").and_then(|t| t.strip_suffix(')')) {
                let args = split_top_level(inner, ',').ok_or_else(|| fail("malformed C(...)"))?;
                let column = args.first().map(|a| a.trim()).unwrap_or("");
                if !is_identifier(column) {
                    return Err(fail("C(...) must name a column first"));
                }
                let reference = match args.len() {
                    1 => None,
                    2 => Some(
                        args.get(1)
                            .and_then(|a| parse_treatment(a))
                            .ok_or_else(|| {
                                fail("the second argument of C(...) must be Treatment('level')")
                            })?,
                    ),
                    _ => return Err(fail("C(...) takes a column and at most Treatment('level')")),
                };
                FixedTerm {
                    label: term.to_string(),
                    column: column.to_string(),
                    kind: TermKind::Categorical { reference },
                }
            } else {
                return Err(fail(&format!(
                    "unsupported term {term:?}: only columns, C(column[, Treatment('level')]), 1 and (1 | G)"
                )));
            };
            if parsed.column == response {
                return Err(fail("the response cannot also be a fixed effect"));
            }
            if fixed.iter().any(|f| f.column == parsed.column) {
                return Err(fail(&format!("column {:?} appears twice", parsed.column)));
            }
            fixed.push(parsed);
        }
        let grouping = grouping.ok_or_else(|| fail("no random intercept (1 | G)"))?;
        if grouping == response || fixed.iter().any(|f| f.column == grouping) {
            return Err(fail(
                "the grouping column cannot also be the response or a fixed effect",
            ));
        }
        Ok(Formula {
            response: response.to_string(),
            fixed,
            grouping,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_the_thesis_formula() {
        let f = Formula::parse("y ~ 1 + Condition + Side + (1 | Subject)").unwrap();
        assert_eq!(f.response, "y");
        assert_eq!(f.grouping, "Subject");
        assert_eq!(f.fixed.len(), 2);
        assert_eq!(f.fixed[0].column, "Condition");
        assert_eq!(f.fixed[1].kind, TermKind::Auto);
        // Intercept implicit, random term anywhere, no spaces.
        let g = Formula::parse("y~(1|Subject)+Condition+Side").unwrap();
        assert_eq!(g.fixed, f.fixed);
    }

    #[test]
    fn parses_reference_overrides() {
        let f = Formula::parse("angle ~ 1 + C(Condition, Treatment('shoe')) + C(Side) + (1|S)")
            .unwrap();
        assert_eq!(
            f.fixed[0].kind,
            TermKind::Categorical {
                reference: Some("shoe".into())
            }
        );
        assert_eq!(f.fixed[0].label, "C(Condition, Treatment('shoe'))");
        assert_eq!(f.fixed[1].kind, TermKind::Categorical { reference: None });
        let g =
            Formula::parse("a ~ C(Condition, Treatment(reference=\"bare foot\")) + (1|S)").unwrap();
        assert_eq!(
            g.fixed[0].kind,
            TermKind::Categorical {
                reference: Some("bare foot".into())
            }
        );
    }

    #[test]
    fn refuses_outside_the_family() {
        for bad in [
            "y 1 + A + (1|G)",
            "y ~ 1 + A",
            "y ~ A + (1|G) + (1|H)",
            "y ~ A:B + (1|G)",
            "y ~ A*B + (1|G)",
            "y ~ 0 + A + (1|G)",
            "y ~ A - 1 + (1|G)",
            "y ~ (A|G)",
            "y ~ A + + (1|G)",
            "y ~ A + (1|G",
            "y ~ log(A) + (1|G)",
            "y ~ A + A + (1|G)",
            "y ~ y + (1|G)",
            "y ~ G + (1|G)",
            "y + z ~ A + (1|G)",
            "y ~ C(A, Sum) + (1|G)",
        ] {
            assert!(
                matches!(Formula::parse(bad), Err(LmmError::Formula { .. })),
                "{bad}"
            );
        }
    }
}
