//! The fitness formula: an arithmetic expression over component names, written as in the thesis
//! (`0.1*dist + 0.2*touch + 0.1*open_far*close_near + 0.5*grasp + 0.2*grasp_succ`).
//!
//! Grammar (parsed by recursive descent; `*` and `/` bind tighter than `+` and `-`):
//!
//! ```text
//! expr    := term (("+" | "-") term)*
//! term    := unary (("*" | "/") unary)*
//! unary   := "-" unary | primary
//! primary := number | component | "(" expr ")"
//! ```
//!
//! A formula is compiled once to a small stack program, so scoring a trial allocates nothing.

use kinevo_sim::trial::TrialOutcome;
use kinevo_sim::{Component, FitnessComponents};

/// Why a formula was refused; `position` is a 1-based character column.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FormulaError {
    #[error("unknown fitness component `{name}` at column {position}; known components: {known}")]
    UnknownComponent {
        name: String,
        position: usize,
        known: String,
    },
    #[error("fitness formula: {message} at column {position}")]
    Syntax { message: String, position: usize },
    #[error("fitness formula is empty")]
    Empty,
    #[error(
        "fitness formula gives {value} at {at} (a division by zero or an overflow); every component lies in [0, 1], so the formula must be a finite number for all of them"
    )]
    NonFinite { at: String, value: f64 },
    #[error(
        "fitness formula can divide by zero: a divisor ranges over [{lo}, {hi}] as the components range over [0, 1]; keep every divisor away from 0 (e.g. 1/(0.5 + dist))"
    )]
    DivisorCanBeZero { lo: f64, hi: f64 },
    #[error(
        "fitness formula can overflow: it reaches [{lo}, {hi}] as the components range over [0, 1]; keep it within the range of a 64-bit float"
    )]
    CanOverflow { lo: f64, hi: f64 },
}

/// Deepest nesting the parser accepts.
const MAX_NESTING: usize = 32;
/// Intermediate values the evaluator holds at most.
const EVAL_STACK: usize = 64;

#[derive(Clone, Copy, Debug, PartialEq)]
enum Op {
    Const(f64),
    Load(Component),
    Add,
    Sub,
    Mul,
    Div,
    Neg,
}

/// A parsed, checked formula.
#[derive(Clone, Debug, PartialEq)]
pub struct FitnessFormula {
    source: String,
    program: Vec<Op>,
}

impl FitnessFormula {
    /// Parses `source`, checking every name against [`Component::ALL`].
    pub fn parse(source: &str) -> Result<Self, FormulaError> {
        let tokens = tokenize(source)?;
        if tokens.is_empty() {
            return Err(FormulaError::Empty);
        }
        let mut parser = Parser {
            tokens: &tokens,
            at: 0,
            program: Vec::new(),
            nesting: 0,
            end: source.chars().count() + 1,
        };
        parser.expr()?;
        if let Some(t) = tokens.get(parser.at) {
            return Err(FormulaError::Syntax {
                message: format!("unexpected `{}`", t.text),
                position: t.position,
            });
        }
        let depth = max_stack_depth(&parser.program);
        if depth > EVAL_STACK {
            return Err(FormulaError::Syntax {
                message: format!("the formula needs more than {EVAL_STACK} intermediate values"),
                position: 1,
            });
        }
        let formula = FitnessFormula {
            source: source.trim().to_owned(),
            program: parser.program,
        };
        formula.check_finite_at_the_corners()?;
        formula.check_finite_inside()?;
        Ok(formula)
    }

    /// Refuses a formula that can be non-finite anywhere in the component cube, by interval
    /// arithmetic: every component is the interval [0, 1], every step of the program bounds its
    /// result, and a divisor whose bounds enclose 0, or a bound that overflows, is refused. The
    /// bounds can be wider than the formula's true range (`dist - dist` is [−1, 1]), so a formula
    /// that only seems to reach 0 is refused too — with the interval, so the fix is plain.
    fn check_finite_inside(&self) -> Result<(), FormulaError> {
        let mut stack: Vec<(f64, f64)> = Vec::with_capacity(EVAL_STACK);
        for op in &self.program {
            match *op {
                Op::Const(v) => stack.push((v, v)),
                Op::Load(_) => stack.push((0.0, 1.0)),
                Op::Neg => {
                    let (lo, hi) = stack.pop().expect("the parser balanced the program");
                    stack.push((-hi, -lo));
                }
                binary => {
                    let (c, d) = stack.pop().expect("the parser balanced the program");
                    let (a, b) = stack.pop().expect("the parser balanced the program");
                    let products = |x: [f64; 4]| {
                        let lo = x.iter().copied().fold(f64::INFINITY, f64::min);
                        let hi = x.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                        (lo, hi)
                    };
                    let bounds = match binary {
                        Op::Add => (a + c, b + d),
                        Op::Sub => (a - d, b - c),
                        Op::Mul => products([a * c, a * d, b * c, b * d]),
                        Op::Div => {
                            if c <= 0.0 && d >= 0.0 {
                                return Err(FormulaError::DivisorCanBeZero { lo: c, hi: d });
                            }
                            products([a / c, a / d, b / c, b / d])
                        }
                        _ => unreachable!("unary ops handled above"),
                    };
                    if !(bounds.0.is_finite() && bounds.1.is_finite()) {
                        return Err(FormulaError::CanOverflow {
                            lo: bounds.0,
                            hi: bounds.1,
                        });
                    }
                    stack.push(bounds);
                }
            }
        }
        Ok(())
    }

    /// Refuses a formula that is infinite or NaN where its components are 0 or 1 (every corner
    /// of the unit cube they live in): `1/0`, `dist/touch`, `1e308*1e308*dist` — naming the
    /// corner. [`Self::check_finite_inside`] then covers the inside (`1/(dist-0.3)`).
    fn check_finite_at_the_corners(&self) -> Result<(), FormulaError> {
        let used = self.components();
        // At most 2^9 corners: nine components exist.
        for corner in 0u32..(1 << used.len()) {
            let mut c = FitnessComponents::default();
            for (k, &component) in used.iter().enumerate() {
                c.set(component, f64::from((corner >> k) & 1));
            }
            let value = self.evaluate(&c);
            if !value.is_finite() {
                let at = if used.is_empty() {
                    "any components".to_owned()
                } else {
                    used.iter()
                        .map(|&u| format!("{} = {}", u.name(), c.get(u)))
                        .collect::<Vec<_>>()
                        .join(", ")
                };
                return Err(FormulaError::NonFinite { at, value });
            }
        }
        Ok(())
    }

    /// The formula as written.
    pub fn source(&self) -> &str {
        &self.source
    }

    /// The components the formula reads, in first-use order.
    pub fn components(&self) -> Vec<Component> {
        let mut used = Vec::new();
        for op in &self.program {
            if let Op::Load(c) = op
                && !used.contains(c)
            {
                used.push(*c);
            }
        }
        used
    }

    /// The fitness of one trial.
    pub fn evaluate(&self, components: &FitnessComponents) -> f64 {
        // Formulas are a handful of terms; a fixed array keeps scoring allocation-free.
        let mut stack = [0.0f64; EVAL_STACK];
        let mut top = 0usize;
        for op in &self.program {
            match *op {
                Op::Const(v) => {
                    stack[top] = v;
                    top += 1;
                }
                Op::Load(c) => {
                    stack[top] = components.get(c);
                    top += 1;
                }
                Op::Neg => stack[top - 1] = -stack[top - 1],
                binary => {
                    top -= 1;
                    let (a, b) = (stack[top - 1], stack[top]);
                    stack[top - 1] = match binary {
                        Op::Add => a + b,
                        Op::Sub => a - b,
                        Op::Mul => a * b,
                        Op::Div => a / b,
                        _ => unreachable!("unary ops handled above"),
                    };
                }
            }
        }
        stack[0]
    }
}

impl std::fmt::Display for FitnessFormula {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.source)
    }
}

#[derive(Debug, Clone, PartialEq)]
enum Kind {
    Number(f64),
    Name,
    Plus,
    Minus,
    Star,
    Slash,
    Open,
    Close,
}

#[derive(Debug, Clone)]
struct Token {
    kind: Kind,
    text: String,
    position: usize,
}

fn tokenize(source: &str) -> Result<Vec<Token>, FormulaError> {
    let chars: Vec<char> = source.chars().collect();
    let mut tokens = Vec::new();
    let mut i = 0;
    while i < chars.len() {
        let c = chars[i];
        let position = i + 1;
        let single = match c {
            '+' => Some(Kind::Plus),
            '-' => Some(Kind::Minus),
            '*' => Some(Kind::Star),
            '/' => Some(Kind::Slash),
            '(' => Some(Kind::Open),
            ')' => Some(Kind::Close),
            _ => None,
        };
        if c.is_whitespace() {
            i += 1;
        } else if let Some(kind) = single {
            tokens.push(Token {
                kind,
                text: c.to_string(),
                position,
            });
            i += 1;
        } else if c.is_ascii_digit() || c == '.' {
            let start = i;
            while i < chars.len() && (chars[i].is_ascii_digit() || chars[i] == '.') {
                i += 1;
            }
            // Scientific notation: 1e-3.
            if i < chars.len() && (chars[i] == 'e' || chars[i] == 'E') {
                let mut j = i + 1;
                if j < chars.len() && (chars[j] == '+' || chars[j] == '-') {
                    j += 1;
                }
                if j < chars.len() && chars[j].is_ascii_digit() {
                    i = j;
                    while i < chars.len() && chars[i].is_ascii_digit() {
                        i += 1;
                    }
                }
            }
            let text: String = chars[start..i].iter().collect();
            let value = text.parse::<f64>().map_err(|_| FormulaError::Syntax {
                message: format!("`{text}` is not a number"),
                position,
            })?;
            tokens.push(Token {
                kind: Kind::Number(value),
                text,
                position,
            });
        } else if c.is_alphabetic() || c == '_' {
            let start = i;
            while i < chars.len() && (chars[i].is_alphanumeric() || chars[i] == '_') {
                i += 1;
            }
            tokens.push(Token {
                kind: Kind::Name,
                text: chars[start..i].iter().collect(),
                position,
            });
        } else {
            return Err(FormulaError::Syntax {
                message: format!("unexpected character `{c}`"),
                position,
            });
        }
    }
    Ok(tokens)
}

struct Parser<'a> {
    tokens: &'a [Token],
    at: usize,
    program: Vec<Op>,
    /// Open parentheses and unary minuses around the current token: bounded so that hostile
    /// input cannot overflow the parser's stack.
    nesting: usize,
    end: usize,
}

impl Parser<'_> {
    fn peek(&self) -> Option<&Kind> {
        self.tokens.get(self.at).map(|t| &t.kind)
    }

    fn expr(&mut self) -> Result<(), FormulaError> {
        self.term()?;
        while let Some(op) = match self.peek() {
            Some(Kind::Plus) => Some(Op::Add),
            Some(Kind::Minus) => Some(Op::Sub),
            _ => None,
        } {
            self.at += 1;
            self.term()?;
            self.program.push(op);
        }
        Ok(())
    }

    fn term(&mut self) -> Result<(), FormulaError> {
        self.unary()?;
        while let Some(op) = match self.peek() {
            Some(Kind::Star) => Some(Op::Mul),
            Some(Kind::Slash) => Some(Op::Div),
            _ => None,
        } {
            self.at += 1;
            self.unary()?;
            self.program.push(op);
        }
        Ok(())
    }

    fn unary(&mut self) -> Result<(), FormulaError> {
        self.nesting += 1;
        if self.nesting > MAX_NESTING {
            let position = self.tokens.get(self.at).map_or(self.end, |t| t.position);
            return Err(FormulaError::Syntax {
                message: format!("more than {MAX_NESTING} nested parentheses or signs"),
                position,
            });
        }
        let result = if self.peek() == Some(&Kind::Minus) {
            self.at += 1;
            self.unary().map(|()| self.program.push(Op::Neg))
        } else {
            self.primary()
        };
        self.nesting -= 1;
        result
    }

    fn primary(&mut self) -> Result<(), FormulaError> {
        let Some(token) = self.tokens.get(self.at) else {
            return Err(FormulaError::Syntax {
                message: "the formula ends where a number, component or `(` should follow".into(),
                position: self.end,
            });
        };
        self.at += 1;
        match &token.kind {
            Kind::Number(v) => self.program.push(Op::Const(*v)),
            Kind::Name => {
                let c = Component::from_name(&token.text).ok_or_else(|| {
                    FormulaError::UnknownComponent {
                        name: token.text.clone(),
                        position: token.position,
                        known: Component::names().join(", "),
                    }
                })?;
                self.program.push(Op::Load(c));
            }
            Kind::Open => {
                self.expr()?;
                match self.tokens.get(self.at) {
                    Some(t) if t.kind == Kind::Close => self.at += 1,
                    Some(t) => {
                        return Err(FormulaError::Syntax {
                            message: format!("expected `)` but found `{}`", t.text),
                            position: t.position,
                        });
                    }
                    None => {
                        return Err(FormulaError::Syntax {
                            message: "unclosed `(`".into(),
                            position: token.position,
                        });
                    }
                }
            }
            _ => {
                return Err(FormulaError::Syntax {
                    message: format!("unexpected `{}`", token.text),
                    position: token.position,
                });
            }
        }
        Ok(())
    }
}

fn max_stack_depth(program: &[Op]) -> usize {
    let (mut depth, mut max) = (0usize, 0usize);
    for op in program {
        match op {
            Op::Const(_) | Op::Load(_) => depth += 1,
            Op::Neg => {}
            _ => depth -= 1,
        }
        max = max.max(depth);
    }
    max
}

/// The mean over trials of the formula's score. A failed trial scores 0, and so does a trial
/// the formula gives no finite number for — which parsing rules out for components in [0, 1],
/// so such a trial is counted (`kinevo_non_finite_scores_total`) and logged: a history never
/// holds a non-finite fitness.
pub fn individual_fitness(formula: &FitnessFormula, trials: &[TrialOutcome]) -> f64 {
    if trials.is_empty() {
        return 0.0;
    }
    // Each trial's score once: a failed trial scores 0.
    let raw: Vec<f64> = raw_scores(formula, trials).collect();
    let non_finite = raw.iter().filter(|v| !v.is_finite()).count();
    if non_finite > 0 {
        // Parsing proved the formula finite on [0, 1]⁹: components outside it reached the
        // master (a corrupt report or history). Not silent: counted and said.
        crate::telemetry::non_finite_scores(non_finite);
        tracing::warn!(
            "the fitness formula `{formula}` gave no finite number for {non_finite} of {} trial(s) (components outside [0, 1]?); they score 0",
            trials.len()
        );
    }
    let scores = || raw.iter().map(|&v| finite_or_zero(v));
    let n = trials.len() as f64;
    let mean = scores().sum::<f64>() / n;
    if mean.is_finite() {
        mean
    } else {
        // Finite scores whose sum overflows (1e308 + 1e308): divide before summing.
        scores().map(|v| v / n).sum()
    }
}

/// Each trial's score as [`individual_fitness`] averages it: 0 for a failed trial and for one
/// the formula gives no finite number for ([`individual_fitness`] says so).
pub fn trial_scores<'a>(
    formula: &'a FitnessFormula,
    trials: &'a [TrialOutcome],
) -> impl Iterator<Item = f64> + 'a {
    raw_scores(formula, trials).map(finite_or_zero)
}

fn raw_scores<'a>(
    formula: &'a FitnessFormula,
    trials: &'a [TrialOutcome],
) -> impl Iterator<Item = f64> + 'a {
    trials.iter().map(|t| {
        if t.failure.is_some() {
            0.0
        } else {
            formula.evaluate(&t.components)
        }
    })
}

fn finite_or_zero(v: f64) -> f64 {
    if v.is_finite() { v } else { 0.0 }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn formulas_that_divide_by_zero_or_overflow_are_refused_with_where() {
        for (formula, at) in [
            ("dist/(touch-touch)", "dist = 0, touch = 0"),
            ("1/0", "any components"),
            ("1e308*1e308*dist", "dist = 0"),
            ("grasp/touch", "grasp = 0, touch = 0"),
        ] {
            let err = FitnessFormula::parse(formula).unwrap_err();
            assert!(
                matches!(err, FormulaError::NonFinite { .. }),
                "{formula}: {err}"
            );
            assert!(err.to_string().contains(at), "{formula}: {err}");
        }
        // Division is fine where the divisor cannot reach 0.
        assert!(FitnessFormula::parse("grasp/(1+force)").is_ok());
        assert!(FitnessFormula::parse("dist/(0.5+touch) - 1/(force-2)").is_ok());
    }

    #[test]
    fn formulas_that_are_non_finite_only_inside_the_component_cube_are_refused() {
        for (formula, says) in [
            ("1/(dist-0.5)", "ranges over [-0.5, 0.5]"),
            ("grasp/(touch-0.3)", "divide by zero"),
            ("1/(dist*dist-0.25)", "divide by zero"),
            ("1e200*(1e200*(dist-0.5))", "overflow"),
        ] {
            let err = FitnessFormula::parse(formula).unwrap_err();
            assert!(err.to_string().contains(says), "{formula}: {err}");
            assert!(!err.to_string().contains('\n'), "one line: {err}");
        }
    }

    /// Thesis eq. 4.2, 4.10, 4.12 and 4.13, as the presets write them.
    pub const EQ_4_2: &str =
        "0.1*dist + 0.2*touch + 0.1*open_far*close_near + 0.5*grasp + 0.2*grasp_succ";
    pub const EQ_4_10: &str =
        "0.1*dist + 0.2*touch + 0.1*open_far*close_near + 0.5*grasp + 0.2*grasp_succ - 0.05*force";
    pub const EQ_4_12: &str = "0.1*dist + 0.3*grasp + 0.2*grasp_succ + 0.5*move";
    pub const EQ_4_13: &str = "0.1*dist + 0.3*grasp + 0.1*grasp_succ + 0.5*move - 0.05*force";

    fn sample() -> FitnessComponents {
        // dist touch open_far close_near grasp grasp_succ move force demo_dist
        FitnessComponents([0.9, 1.0, 0.8, 0.5, 0.4, 1.0, 0.3, 2.0, 0.7])
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-12
    }

    #[test]
    fn thesis_equations_parse_and_score_as_by_hand() {
        let c = sample();
        let by_hand = [
            (EQ_4_2, 0.09 + 0.2 + 0.1 * 0.4 + 0.2 + 0.2),
            (EQ_4_10, 0.09 + 0.2 + 0.04 + 0.2 + 0.2 - 0.1),
            (EQ_4_12, 0.09 + 0.12 + 0.2 + 0.15),
            (EQ_4_13, 0.09 + 0.12 + 0.1 + 0.15 - 0.1),
        ];
        for (source, expected) in by_hand {
            let f = FitnessFormula::parse(source).unwrap();
            assert!(
                close(f.evaluate(&c), expected),
                "{source}: {}",
                f.evaluate(&c)
            );
        }
    }

    #[test]
    fn precedence_parentheses_and_unary_minus() {
        let c = sample();
        let f = |s: &str| FitnessFormula::parse(s).unwrap().evaluate(&c);
        assert!(close(f("1 + 2 * 3"), 7.0));
        assert!(close(f("(1 + 2) * 3"), 9.0));
        assert!(close(f("-dist"), -0.9));
        assert!(close(f("2 - -1"), 3.0));
        assert!(close(f("8 / 2 / 2"), 2.0));
        assert!(close(f("1e-1 * force"), 0.2));
        assert!(close(f("grasp + 0.1*demo_dist"), 0.47));
    }

    #[test]
    fn unknown_name_is_named_in_the_error() {
        let err = FitnessFormula::parse("0.1*dist + 0.2*tuoch").unwrap_err();
        let msg = err.to_string();
        assert!(matches!(err, FormulaError::UnknownComponent { .. }));
        assert!(
            msg.contains("`tuoch`") && msg.contains("column 16"),
            "{msg}"
        );
        assert!(msg.contains("grasp_succ"), "lists the known names: {msg}");
    }

    #[test]
    fn syntax_errors_say_where() {
        for (bad, col) in [
            ("0.1*", 5),
            ("(dist", 1),
            ("dist dist", 6),
            ("dist $", 6),
            ("1..2", 1),
        ] {
            match FitnessFormula::parse(bad) {
                Err(FormulaError::Syntax { position, .. }) => assert_eq!(position, col, "{bad}"),
                other => panic!("{bad}: {other:?}"),
            }
        }
        assert_eq!(FitnessFormula::parse("  "), Err(FormulaError::Empty));
        let deep = format!("{}dist{}", "(".repeat(1000), ")".repeat(1000));
        assert!(matches!(
            FitnessFormula::parse(&deep),
            Err(FormulaError::Syntax { .. })
        ));
    }

    #[test]
    fn lists_the_components_it_reads() {
        let f = FitnessFormula::parse(EQ_4_12).unwrap();
        assert_eq!(
            f.components(),
            vec![
                Component::Dist,
                Component::Grasp,
                Component::GraspSucc,
                Component::Move
            ]
        );
    }
}
