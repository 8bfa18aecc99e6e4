//! Parser for the infix expressions written in model and trajectory files.
//!
//! Grammar: `+ - * /`, `^` with an integer exponent, unary minus, parentheses, numbers,
//! `pi`, identifiers resolved by the caller, and the functions `sin cos tan abs sign
//! sqrt atan atan2`. Errors carry the column where parsing failed.

use crate::expr::{Arena, NodeId};

/// A parse failure at a column (1-based) of the expression text.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("column {column}: {message}")]
pub struct ParseError {
    /// 1-based column in the expression string.
    pub column: usize,
    /// What went wrong.
    pub message: String,
}

#[derive(Clone, Debug, PartialEq)]
enum Tok {
    Num(f64),
    Ident(String),
    Op(char),
}

fn lex(text: &str) -> Result<Vec<(Tok, usize)>, ParseError> {
    let chars: Vec<char> = text.chars().collect();
    let mut out = Vec::new();
    let mut i = 0;
    while i < chars.len() {
        let c = chars[i];
        if c.is_whitespace() {
            i += 1;
        } else if c.is_ascii_digit()
            || (c == '.' && chars.get(i + 1).is_some_and(|d| d.is_ascii_digit()))
        {
            let start = i;
            while i < chars.len() && (chars[i].is_ascii_digit() || chars[i] == '.') {
                i += 1;
            }
            if i < chars.len() && (chars[i] == 'e' || chars[i] == 'E') {
                let save = i;
                i += 1;
                if i < chars.len() && (chars[i] == '+' || chars[i] == '-') {
                    i += 1;
                }
                if i < chars.len() && chars[i].is_ascii_digit() {
                    while i < chars.len() && chars[i].is_ascii_digit() {
                        i += 1;
                    }
                } else {
                    i = save;
                }
            }
            let s: String = chars[start..i].iter().collect();
            let v: f64 = s.parse().map_err(|_| ParseError {
                column: start + 1,
                message: format!("malformed number `{s}`"),
            })?;
            out.push((Tok::Num(v), start + 1));
        } else if c.is_alphabetic() || c == '_' {
            let start = i;
            while i < chars.len() && (chars[i].is_alphanumeric() || chars[i] == '_') {
                i += 1;
            }
            out.push((Tok::Ident(chars[start..i].iter().collect()), start + 1));
        } else if "+-*/^(),".contains(c) {
            out.push((Tok::Op(c), i + 1));
            i += 1;
        } else {
            return Err(ParseError {
                column: i + 1,
                message: format!("unexpected character `{c}`"),
            });
        }
    }
    Ok(out)
}

struct Parser<'a, F: FnMut(&str) -> Option<NodeId>> {
    toks: Vec<(Tok, usize)>,
    pos: usize,
    end_col: usize,
    arena: &'a mut Arena,
    resolve: F,
}

impl<F: FnMut(&str) -> Option<NodeId>> Parser<'_, F> {
    fn col(&self) -> usize {
        self.toks.get(self.pos).map_or(self.end_col, |t| t.1)
    }

    fn err<T>(&self, message: impl Into<String>) -> Result<T, ParseError> {
        Err(ParseError {
            column: self.col(),
            message: message.into(),
        })
    }

    fn peek_op(&self, c: char) -> bool {
        matches!(self.toks.get(self.pos), Some((Tok::Op(o), _)) if *o == c)
    }

    fn expect_op(&mut self, c: char) -> Result<(), ParseError> {
        if self.peek_op(c) {
            self.pos += 1;
            Ok(())
        } else {
            self.err(format!("expected `{c}`"))
        }
    }

    fn expr(&mut self) -> Result<NodeId, ParseError> {
        let mut acc = self.term()?;
        loop {
            if self.peek_op('+') {
                self.pos += 1;
                let t = self.term()?;
                acc = self.arena.add(acc, t);
            } else if self.peek_op('-') {
                self.pos += 1;
                let t = self.term()?;
                acc = self.arena.sub(acc, t);
            } else {
                return Ok(acc);
            }
        }
    }

    fn term(&mut self) -> Result<NodeId, ParseError> {
        let mut acc = self.unary()?;
        loop {
            if self.peek_op('*') {
                self.pos += 1;
                let t = self.unary()?;
                acc = self.arena.mul(acc, t);
            } else if self.peek_op('/') {
                self.pos += 1;
                let t = self.unary()?;
                acc = self.arena.div(acc, t);
            } else {
                return Ok(acc);
            }
        }
    }

    fn unary(&mut self) -> Result<NodeId, ParseError> {
        if self.peek_op('-') {
            self.pos += 1;
            let u = self.unary()?;
            return Ok(self.arena.neg(u));
        }
        if self.peek_op('+') {
            self.pos += 1;
            return self.unary();
        }
        self.power()
    }

    fn power(&mut self) -> Result<NodeId, ParseError> {
        let base = self.atom()?;
        if !self.peek_op('^') {
            return Ok(base);
        }
        self.pos += 1;
        let negative = if self.peek_op('-') {
            self.pos += 1;
            true
        } else {
            false
        };
        match self.toks.get(self.pos).cloned() {
            Some((Tok::Num(v), _)) if v.fract() == 0.0 && v.abs() <= 64.0 => {
                self.pos += 1;
                let n = v as i32;
                Ok(self.arena.powi(base, if negative { -n } else { n }))
            }
            _ => self.err("exponent must be an integer literal between -64 and 64"),
        }
    }

    fn atom(&mut self) -> Result<NodeId, ParseError> {
        let Some((tok, _)) = self.toks.get(self.pos).cloned() else {
            return self.err("unexpected end of expression");
        };
        match tok {
            Tok::Num(v) => {
                self.pos += 1;
                Ok(self.arena.constant(v))
            }
            Tok::Op('(') => {
                self.pos += 1;
                let e = self.expr()?;
                self.expect_op(')')?;
                Ok(e)
            }
            Tok::Ident(name) => {
                self.pos += 1;
                if self.peek_op('(') {
                    self.pos += 1;
                    let mut args = vec![self.expr()?];
                    while self.peek_op(',') {
                        self.pos += 1;
                        args.push(self.expr()?);
                    }
                    self.expect_op(')')?;
                    self.call(&name, &args)
                } else if name == "pi" {
                    Ok(self.arena.constant(std::f64::consts::PI))
                } else {
                    match (self.resolve)(&name) {
                        Some(id) => Ok(id),
                        None => {
                            self.pos -= 1;
                            self.err(format!("unknown symbol `{name}`"))
                        }
                    }
                }
            }
            Tok::Op(c) => self.err(format!("unexpected `{c}`")),
        }
    }

    fn call(&mut self, name: &str, args: &[NodeId]) -> Result<NodeId, ParseError> {
        let one = |p: &Self| -> Result<NodeId, ParseError> {
            if args.len() == 1 {
                Ok(args[0])
            } else {
                p.err(format!("`{name}` takes one argument, got {}", args.len()))
            }
        };
        Ok(match name {
            "sin" => {
                let x = one(self)?;
                self.arena.sin(x)
            }
            "cos" => {
                let x = one(self)?;
                self.arena.cos(x)
            }
            "tan" => {
                let x = one(self)?;
                self.arena.tan(x)
            }
            "abs" => {
                let x = one(self)?;
                self.arena.abs(x)
            }
            "sign" => {
                let x = one(self)?;
                self.arena.sign(x)
            }
            "sqrt" => {
                let x = one(self)?;
                self.arena.sqrt(x)
            }
            "atan" => {
                let x = one(self)?;
                self.arena.atan(x)
            }
            "exp" => {
                let x = one(self)?;
                self.arena.exp(x)
            }
            "ln" => {
                let x = one(self)?;
                self.arena.ln(x)
            }
            "atan2" => {
                if args.len() != 2 {
                    return self.err(format!("`atan2` takes two arguments, got {}", args.len()));
                }
                self.arena.atan2(args[0], args[1])
            }
            _ => {
                return self.err(format!("unknown function `{name}`"));
            }
        })
    }
}

/// Parse `text` into the arena, resolving identifiers with `resolve`.
pub fn parse_expr(
    arena: &mut Arena,
    text: &str,
    resolve: impl FnMut(&str) -> Option<NodeId>,
) -> Result<NodeId, ParseError> {
    let toks = lex(text)?;
    let end_col = text.chars().count() + 1;
    if toks.is_empty() {
        return Err(ParseError {
            column: 1,
            message: "empty expression".into(),
        });
    }
    let mut p = Parser {
        toks,
        pos: 0,
        end_col,
        arena,
        resolve,
    };
    let e = p.expr()?;
    if p.pos != p.toks.len() {
        return p.err("unexpected trailing input");
    }
    Ok(e)
}

/// Identifiers an expression refers to (function names excluded); empty if it does not lex.
pub fn referenced_names(text: &str) -> Vec<String> {
    let Ok(toks) = lex(text) else {
        return Vec::new();
    };
    let mut out = Vec::new();
    for (i, (t, _)) in toks.iter().enumerate() {
        if let Tok::Ident(name) = t {
            let is_call = matches!(toks.get(i + 1), Some((Tok::Op('('), _)));
            if !is_call && !out.contains(name) {
                out.push(name.clone());
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<String, ParseError> {
        let mut a = Arena::new();
        let x = a.symbol("x");
        let y = a.symbol("y");
        let e = parse_expr(&mut a, text, |n| match n {
            "x" => Some(x),
            "y" => Some(y),
            _ => None,
        })?;
        Ok(a.describe(e))
    }

    #[test]
    fn precedence_and_canonical_forms() {
        assert_eq!(parse("x + 2*y*x - x").unwrap(), "(2*(x*y))");
        assert_eq!(parse("-(x - y)").unwrap(), "(-x + y)");
        assert_eq!(parse("x^2 * x^-1").unwrap(), "x");
        assert_eq!(parse("2^3").unwrap(), "8");
        assert_eq!(parse("1.5e1 + x").unwrap(), "(x + 15)");
    }

    #[test]
    fn errors_name_the_column() {
        assert_eq!(parse("x + z").unwrap_err().column, 5);
        assert_eq!(parse("x +").unwrap_err().column, 4);
        assert_eq!(
            parse("foo(x)").unwrap_err().message,
            "unknown function `foo`"
        );
        assert_eq!(parse("x ^ y").unwrap_err().column, 5);
        assert_eq!(parse("(x").unwrap_err().message, "expected `)`");
        assert_eq!(parse("x $").unwrap_err().column, 3);
        assert!(parse("").is_err());
        assert!(parse("atan2(x)").is_err());
    }
}
