//! The solver files: the Cassandra `.pomdp` export read back by a parser written here, and
//! APPL `.policy` imports, against the runtime's model.
//!
//! The parser below reads the subset of Cassandra's format that `write_pomdp` emits (counts,
//! `start:` as a full vector, `T`/`O`/`R` entries and rows, `*` wildcards, `#` comments, later
//! entries overriding earlier ones) and rejects everything else, so an export that strays from
//! the format fails here rather than in the solver. Transition and observation rows must sum
//! to 1 within 1e-12; observation probabilities and the start belief must equal the runtime's
//! values exactly (the file prints round-trip decimals). Imported policy values are compared
//! with 6-significant-digit tolerance (`1e-5` relative), the precision APPL writes.

use plume_runtime::case::{Case, Preset};
use plume_runtime::grid::{Action, Cell, Grid};
use plume_runtime::model::{HitModel, Likelihood};
use plume_runtime::prior::initial_belief;
use plume_tests::fixtures_dir;
use plume_trainer::io::pomdp_export::{
    FOUND_STATE, agent_centred_index, found_observation, solver_initial_hits, solver_state,
    write_pomdp,
};
use plume_trainer::io::sarsop_policy::{AlphaVectorSet, read_sarsop_policy};
use std::collections::BTreeMap;

const ROW_SUM_TOL: f64 = 1e-12;
const POLICY_REL_TOL: f64 = 1e-5;

// ---------------------------------------------------------------------------------------------
// A parser for the Cassandra subset.

/// A `.pomdp` file as the parser read it.
#[derive(Debug)]
struct CassandraPomdp {
    discount: f64,
    states: usize,
    actions: usize,
    observations: usize,
    start: Vec<f64>,
    /// Per `a * states + s`: the non-zero `T(a, s, s')`.
    transitions: Vec<BTreeMap<usize, f64>>,
    /// Per `(a * states + s') * observations + o`.
    observation: Vec<f64>,
    /// `R` entries in file order: `(action, start, end, obs, value)`, `None` for `*`.
    rewards: Vec<RewardEntry>,
}

type RewardEntry = (
    Option<usize>,
    Option<usize>,
    Option<usize>,
    Option<usize>,
    f64,
);

impl CassandraPomdp {
    /// `R(a, s, s', o)`: the last matching entry wins, 0 if none matches.
    fn reward(&self, a: usize, s: usize, s_next: usize, o: usize) -> f64 {
        let fits = |spec: Option<usize>, v: usize| spec.is_none_or(|x| x == v);
        self.rewards
            .iter()
            .rev()
            .find(|r| fits(r.0, a) && fits(r.1, s) && fits(r.2, s_next) && fits(r.3, o))
            .map_or(0.0, |r| r.4)
    }
}

struct Tokens<'a> {
    tokens: Vec<(usize, &'a str)>,
    at: usize,
}

impl<'a> Tokens<'a> {
    /// Splits on whitespace and `:`, drops `#` comments; each token keeps its line number.
    fn new(text: &'a str) -> Self {
        let mut tokens = Vec::new();
        for (line_number, line) in text.lines().enumerate() {
            let line = line.split('#').next().unwrap_or("");
            for word in line.split_ascii_whitespace() {
                let mut rest = word;
                while let Some(colon) = rest.find(':') {
                    if colon > 0 {
                        tokens.push((line_number + 1, &rest[..colon]));
                    }
                    tokens.push((line_number + 1, ":"));
                    rest = &rest[colon + 1..];
                }
                if !rest.is_empty() {
                    tokens.push((line_number + 1, rest));
                }
            }
        }
        Tokens { tokens, at: 0 }
    }

    fn peek(&self) -> Option<&'a str> {
        self.tokens.get(self.at).map(|t| t.1)
    }

    fn next(&mut self, what: &str) -> Result<&'a str, String> {
        let token = self
            .tokens
            .get(self.at)
            .ok_or(format!("end of file, expected {what}"))?;
        self.at += 1;
        Ok(token.1)
    }

    fn line(&self) -> usize {
        self.tokens
            .get(self.at.min(self.tokens.len().saturating_sub(1)))
            .map_or(0, |t| t.0)
    }

    fn colon(&mut self) -> Result<(), String> {
        match self.next("':'")? {
            ":" => Ok(()),
            other => Err(format!("line {}: expected ':', got {other:?}", self.line())),
        }
    }

    /// A Cassandra number: `[+-]? (digits [. digits*] | . digits) ([eE] [+-]? digits)?`.
    fn number(&mut self) -> Result<f64, String> {
        let token = self.next("a number")?;
        if !is_cassandra_number(token) {
            return Err(format!("line {}: {token:?} is not a number", self.line()));
        }
        token.parse().map_err(|e| format!("{token:?}: {e}"))
    }

    fn count(&mut self) -> Result<usize, String> {
        let token = self.next("a count")?;
        if !token.bytes().all(|b| b.is_ascii_digit()) {
            return Err(format!(
                "line {}: {token:?} is not a count (names are not supported)",
                self.line()
            ));
        }
        token.parse().map_err(|e| format!("{token:?}: {e}"))
    }

    /// An index below `limit` or `*` (`None`).
    fn index(&mut self, limit: usize, what: &str) -> Result<Option<usize>, String> {
        let token = self.next(what)?;
        if token == "*" {
            return Ok(None);
        }
        if !token.bytes().all(|b| b.is_ascii_digit()) {
            return Err(format!("line {}: {token:?} is not a {what}", self.line()));
        }
        let value: usize = token.parse().map_err(|e| format!("{token:?}: {e}"))?;
        if value >= limit {
            return Err(format!("line {}: {what} {value} >= {limit}", self.line()));
        }
        Ok(Some(value))
    }
}

fn is_cassandra_number(token: &str) -> bool {
    let body = token.strip_prefix(['+', '-']).unwrap_or(token);
    let (mantissa, exponent) = match body.find(['e', 'E']) {
        Some(at) => (&body[..at], Some(&body[at + 1..])),
        None => (body, None),
    };
    let (whole, fraction) = mantissa.split_once('.').unwrap_or((mantissa, ""));
    let digits = |s: &str| s.bytes().all(|b| b.is_ascii_digit());
    // At least one digit on either side of an optional point (`5`, `5.`, `.5`, `5.5`).
    let mantissa_ok =
        digits(whole) && digits(fraction) && !(whole.is_empty() && fraction.is_empty());
    let exponent_ok = exponent.is_none_or(|e| {
        let e = e.strip_prefix(['+', '-']).unwrap_or(e);
        !e.is_empty() && digits(e)
    });
    mantissa_ok && exponent_ok
}

/// Expands an index or `*` over `0..limit`.
fn each(spec: Option<usize>, limit: usize) -> Vec<usize> {
    spec.map_or_else(|| (0..limit).collect(), |v| vec![v])
}

fn parse_cassandra(text: &str) -> Result<CassandraPomdp, String> {
    let mut t = Tokens::new(text);
    let (mut discount, mut values, mut states, mut actions, mut observations) =
        (None, None, None, None, None);
    while let Some(keyword @ ("discount" | "values" | "states" | "actions" | "observations")) =
        t.peek()
    {
        t.next(keyword)?;
        t.colon()?;
        match keyword {
            "discount" => discount = Some(t.number()?),
            "values" => match t.next("reward or cost")? {
                v @ ("reward" | "cost") => values = Some(v),
                other => return Err(format!("values: {other:?}")),
            },
            "states" => states = Some(t.count()?),
            "actions" => actions = Some(t.count()?),
            _ => observations = Some(t.count()?),
        }
    }
    let discount = discount.ok_or("no discount")?;
    if values != Some("reward") {
        return Err("values must be reward".into());
    }
    let (states, actions, observations) = (
        states.ok_or("no states")?,
        actions.ok_or("no actions")?,
        observations.ok_or("no observations")?,
    );
    if t.peek() != Some("start") {
        return Err("no start:".into());
    }
    t.next("start")?;
    t.colon()?;
    let start = (0..states)
        .map(|_| t.number())
        .collect::<Result<Vec<_>, _>>()?;

    let mut transitions = vec![BTreeMap::new(); actions * states];
    let mut observation = vec![0.0; actions * states * observations];
    let mut rewards = Vec::new();
    while let Some(kind) = t.peek() {
        t.next(kind)?;
        t.colon()?;
        match kind {
            "T" => {
                let a = t.index(actions, "action")?;
                t.colon()?;
                let s = t.index(states, "state")?;
                if t.peek() == Some(":") {
                    t.colon()?;
                    let s_next = t.index(states, "state")?;
                    let p = t.number()?;
                    for a in each(a, actions) {
                        for s in each(s, states) {
                            for s_next in each(s_next, states) {
                                transitions[a * states + s].insert(s_next, p);
                            }
                        }
                    }
                } else {
                    let row = (0..states)
                        .map(|_| t.number())
                        .collect::<Result<Vec<_>, _>>()?;
                    for a in each(a, actions) {
                        for s in each(s, states) {
                            let map = &mut transitions[a * states + s];
                            map.clear();
                            map.extend(row.iter().copied().enumerate().filter(|&(_, p)| p != 0.0));
                        }
                    }
                }
            }
            "O" => {
                let a = t.index(actions, "action")?;
                t.colon()?;
                let s_next = t.index(states, "state")?;
                let entries: Vec<(usize, f64)> = if t.peek() == Some(":") {
                    t.colon()?;
                    let o = t.index(observations, "observation")?;
                    let p = t.number()?;
                    each(o, observations).into_iter().map(|o| (o, p)).collect()
                } else {
                    (0..observations)
                        .map(|o| t.number().map(|p| (o, p)))
                        .collect::<Result<_, _>>()?
                };
                for a in each(a, actions) {
                    for s_next in each(s_next, states) {
                        for &(o, p) in &entries {
                            observation[(a * states + s_next) * observations + o] = p;
                        }
                    }
                }
            }
            "R" => {
                let a = t.index(actions, "action")?;
                t.colon()?;
                let s = t.index(states, "state")?;
                t.colon()?;
                let s_next = t.index(states, "state")?;
                t.colon()?;
                let o = t.index(observations, "observation")?;
                let value = t.number()?;
                rewards.push((a, s, s_next, o, value));
            }
            other => return Err(format!("line {}: unexpected {other:?}", t.line())),
        }
    }
    Ok(CassandraPomdp {
        discount,
        states,
        actions,
        observations,
        start,
        transitions,
        observation,
        rewards,
    })
}

// ---------------------------------------------------------------------------------------------
// The export against the model.

/// `d = agent - source` of solver state `k`, derived here independently of the exporter.
fn offset_of(grid: Grid, k: usize) -> (i64, i64) {
    let (nx, ny) = (i64::from(grid.nx()), i64::from(grid.ny()));
    let (wx, wy) = (2 * nx - 1, 2 * ny - 1);
    let (kx, ky) = (k as i64 / wy, k as i64 % wy);
    (
        if kx < nx { kx } else { kx - wx },
        if ky < ny { ky } else { ky - wy },
    )
}

fn state_of(grid: Grid, dx: i64, dy: i64) -> usize {
    let (wx, wy) = (2 * i64::from(grid.nx()) - 1, 2 * i64::from(grid.ny()) - 1);
    (dx.rem_euclid(wx) * wy + dy.rem_euclid(wy)) as usize
}

fn export(case: &Case, discount: f64) -> (String, CassandraPomdp) {
    let mut bytes = Vec::new();
    write_pomdp(case, discount, &mut bytes).expect("export");
    let text = String::from_utf8(bytes).expect("ASCII");
    let parsed = parse_cassandra(&text).unwrap_or_else(|e| panic!("export does not parse: {e}"));
    (text, parsed)
}

fn check_export(case: &Case) {
    let grid = case.grid();
    let (nx, ny) = (i64::from(grid.nx()), i64::from(grid.ny()));
    let (_, pomdp) = export(case, 0.98);
    let states = grid.offsets();
    let hits = case.hit_values();
    let found = found_observation(case);
    assert_eq!(pomdp.discount, 0.98);
    assert_eq!(
        (pomdp.states, pomdp.actions, pomdp.observations),
        (states, 4, hits + 1)
    );
    assert_eq!(found, hits, "found is the last observation");

    // Transitions: rows sum to 1; a move shifts d and stays at the edge; found is absorbing.
    for a in 0..4 {
        let (mx, my) = Action::ALL[a].delta();
        for s in 0..states {
            let row = &pomdp.transitions[a * states + s];
            let total: f64 = row.values().sum();
            assert!(
                (total - 1.0).abs() <= ROW_SUM_TOL,
                "T({a}, {s}) sums to {total}"
            );
            let expected = if s == FOUND_STATE {
                FOUND_STATE
            } else {
                let (dx, dy) = offset_of(grid, s);
                let (tx, ty) = (dx + i64::from(mx), dy + i64::from(my));
                if tx.abs() > nx - 1 || ty.abs() > ny - 1 {
                    s
                } else {
                    state_of(grid, tx, ty)
                }
            };
            assert_eq!(
                row.iter().map(|(&k, &p)| (k, p)).collect::<Vec<_>>(),
                vec![(expected, 1.0)],
                "T({a}, {s}, .)"
            );
        }
    }

    // Observations: rows sum to 1, found on d = 0 only, otherwise the runtime's Pr(h | d).
    let mut table = vec![0.0f64; Likelihood::<f64>::table_len(case)];
    let lik = Likelihood::build(case, &mut table).unwrap();
    for a in 0..4 {
        for s in 0..states {
            let row = &pomdp.observation[(a * states + s) * (hits + 1)..][..hits + 1];
            let total: f64 = row.iter().sum();
            assert!(
                (total - 1.0).abs() <= ROW_SUM_TOL,
                "O({a}, {s}, .) sums to {total}"
            );
            if s == FOUND_STATE {
                assert_eq!(row[found], 1.0);
                continue;
            }
            assert_eq!(row[found], 0.0, "found observed away from the source");
            // An agent-source pair with agent - source = d, other than the exporter's choice.
            let (dx, dy) = offset_of(grid, s);
            let ax = if dx >= 0 { nx - 1 } else { nx - 1 + dx };
            let ay = if dy >= 0 { ny - 1 } else { ny - 1 + dy };
            let agent = Cell::new(ax as u16, ay as u16);
            let source = Cell::new((ax - dx) as u16, (ay - dy) as u16);
            let pr = lik.hit_probabilities(agent, source).unwrap();
            assert_eq!(&row[..hits], &pr[..hits], "O({a}, d = ({dx}, {dy}), .)");
        }
    }

    // Start: b0 (h0 = 1) mapped through solver_state; nothing on the found state.
    assert_eq!(solver_initial_hits(case), 1);
    let mut storage = vec![0.0f64; grid.cells()];
    let b0 = initial_belief(case, &lik, 1, &mut storage).unwrap();
    let mut expected = vec![0.0; states];
    let (a, wy) = (case.start(), 2 * usize::from(grid.ny()) - 1);
    for (index, &p) in b0.probabilities().iter().enumerate() {
        let s = grid.cell(index);
        let centred = (usize::from(grid.nx()) - 1 + usize::from(s.x) - usize::from(a.x)) * wy
            + (usize::from(grid.ny()) - 1 + usize::from(s.y))
            - usize::from(a.y);
        expected[solver_state(grid, centred)] = p;
    }
    assert_eq!(pomdp.start, expected);
    assert_eq!(pomdp.start[FOUND_STATE], 0.0);
    let total: f64 = pomdp.start.iter().sum();
    assert!((total - 1.0).abs() <= ROW_SUM_TOL, "start sums to {total}");

    // Rewards: -1 per step from every state but found, where nothing is ever earned.
    for a in 0..4 {
        for s in 0..states {
            for o in 0..=hits {
                let s_next = pomdp.transitions[a * states + s]
                    .keys()
                    .next()
                    .copied()
                    .unwrap();
                let r = pomdp.reward(a, s, s_next, o);
                assert_eq!(r, if s == FOUND_STATE { 0.0 } else { -1.0 }, "R({a}, {s})");
            }
        }
    }
}

fn isotropic_5x5() -> Case {
    let model = HitModel::Isotropic {
        lambda_over_dx: 1.0,
        r_dt: 1.0,
    };
    let grid = Grid::new(5, 5).unwrap();
    Case::new(
        grid,
        grid.centre(),
        model,
        Case::default_hit_values(&model),
        100,
    )
    .unwrap()
}

#[test]
fn isotropic_small_export_is_the_model_and_compact() {
    let case = Preset::IsotropicSmall.case();
    check_export(&case);
    let (text, _) = export(&case, 0.98);
    eprintln!("isotropic-small .pomdp: {} bytes", text.len());
    assert!(text.len() < 1_000_000, "{} bytes", text.len());
    // A known value: Pr(h = 0 | d = (1, 0)) on isotropic-small (the runtime's documented
    // 0.5447600431114631, to its 1e-12), state 37 = (1 mod 37) * 37 + 0, any action.
    let entry = text
        .split_once("O: 2 : 37 : 0 ")
        .expect("Pr(0 | state 37)")
        .1;
    let first: f64 = entry
        .split_ascii_whitespace()
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert!((first - 0.5447600431114631).abs() < 1e-12, "{first}");
}

/// Whether `text` keeps to the syntax of APPL's fast parser (`readFromFileFast2` in APPL
/// SARSOP's `src/Parser/Cassandra/POMDP.cpp`, read there): `#` comments and blank lines; a
/// preamble of `discount:`, `values: reward` and the three counts, which ends at the third
/// count; then only `start: ` with all its numbers on the line, `T: a : s : s' p`,
/// `O: a : s' : o p` and `R: a : s : * : * r`, with integers for every index. The error names
/// the first line that parser would refuse (it exits on any other statement, and reads a
/// `start:` only from its own line).
fn fast_parser_syntax(text: &str) -> Result<(), String> {
    let mut counts = 0;
    let mut states = 0usize;
    let integers = |fields: &[&str]| fields.iter().all(|f| f.parse::<usize>().is_ok());
    let number = |f: &str| f.parse::<f64>().is_ok();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        let bad = || Err(format!("line {}: {line:.60}", i + 1));
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let (keyword, rest) = line
            .split_once(':')
            .ok_or(format!("line {}: no ':'", i + 1))?;
        let fields: Vec<&str> = rest.split_whitespace().collect();
        if counts < 3 {
            match (keyword, fields.as_slice()) {
                ("discount", [d]) if number(d) => {}
                ("values", ["reward"]) => {}
                ("states" | "actions" | "observations", [n]) if integers(&[n]) => {
                    counts += 1;
                    if keyword == "states" {
                        states = n.parse().unwrap();
                    }
                }
                _ => return bad(),
            }
            continue;
        }
        let ok = match keyword {
            // The parser reads the numbers after exactly "start: ".
            "start" => {
                line.starts_with("start: ")
                    && fields.len() == states
                    && fields.iter().all(|f| number(f))
            }
            "T" | "O" => match fields.as_slice() {
                [a, ":", s, ":", t, p] => integers(&[a, s, t]) && number(p),
                _ => false,
            },
            "R" => match fields.as_slice() {
                [a, ":", s, ":", "*", ":", "*", r] => integers(&[a, s]) && number(r),
                _ => false,
            },
            _ => false,
        };
        if !ok {
            return bad();
        }
    }
    if counts < 3 {
        return Err("the preamble does not give the three counts".into());
    }
    Ok(())
}

#[test]
fn the_export_reads_with_appls_fast_parser_too() {
    // Before: `start:` over 37 lines and `T: * : 0 : 0 1`, `O: * : s'` rows, which the fast
    // parser refuses ("not enough entries in initial belief distribution").
    for case in [Preset::IsotropicSmall.case(), isotropic_5x5()] {
        let (text, _) = export(&case, 0.98);
        fast_parser_syntax(&text).unwrap();
    }
    assert!(fast_parser_syntax("discount: 0.9\nvalues: reward\nstates: 2\nactions: 1\nobservations: 1\nstart:\n0.5 0.5\n").is_err());
    assert!(fast_parser_syntax("discount: 0.9\nvalues: reward\nstates: 2\nactions: 1\nobservations: 1\nT: * : 0 : 0 1\n").is_err());
}

#[test]
fn custom_cases_export_is_the_model() {
    check_export(&isotropic_5x5());
    // Windy, not square, start off-centre: catches x/y and sign mix-ups.
    let windy = Case::new(
        Grid::new(6, 4).unwrap(),
        Cell::new(4, 1),
        HitModel::Windy {
            r_bar: 2.5,
            v_bar: 2.0,
            tau_bar: 150.0,
        },
        2,
        100,
    )
    .unwrap();
    check_export(&windy);
}

#[test]
fn discount_is_validated() {
    let case = isotropic_5x5();
    for bad in [0.0, -0.5, 1.000_001, f64::NAN, f64::INFINITY] {
        assert!(
            write_pomdp(&case, bad, &mut Vec::new()).is_err(),
            "discount {bad}"
        );
    }
    let (_, pomdp) = export(&case, 1.0);
    assert_eq!(pomdp.discount, 1.0);
}

#[test]
fn solver_ordering_matches_the_agent_centred_layout() {
    for grid in [Grid::new(5, 5).unwrap(), Grid::new(6, 4).unwrap()] {
        let (nx, ny) = (i64::from(grid.nx()), i64::from(grid.ny()));
        let wy = 2 * ny - 1;
        for i in 0..grid.offsets() {
            let k = solver_state(grid, i);
            assert_eq!(agent_centred_index(grid, k), i);
            // Agent-centred entry i is u = source - agent = (ix - (nx-1), iy - (ny-1)).
            let (ux, uy) = (i as i64 / wy - (nx - 1), i as i64 % wy - (ny - 1));
            assert_eq!(k, state_of(grid, -ux, -uy), "index {i}");
        }
        let centre = ((nx - 1) * wy + ny - 1) as usize;
        assert_eq!(solver_state(grid, centre), FOUND_STATE);
    }
}

#[test]
fn parser_rejects_what_is_not_cassandra() {
    let good = "discount: 0.9\nvalues: reward\nstates: 2\nactions: 1\nobservations: 1\n\
                start:\n0.5 5.0e-1\nT: 0 : 0 : 1 1\nT: 0 : 1\n0 1\nO: * : *\n1\nR: * : * : * : * -1\n";
    let pomdp = parse_cassandra(good).unwrap();
    assert_eq!(pomdp.transitions[1].get(&1), Some(&1.0));
    assert_eq!(pomdp.reward(0, 1, 0, 0), -1.0);
    let bad = [
        ("no colon", good.replace("T: 0 : 0 : 1 1", "T: 0 0 : 1 1")),
        (
            "state out of range",
            good.replace("T: 0 : 0 : 1 1", "T: 0 : 0 : 2 1"),
        ),
        ("not a number", good.replace("0.5 5.0e-1", "0.5 half")),
        ("nan", good.replace("0.5 5.0e-1", "0.5 nan")),
        ("short start", good.replace("0.5 5.0e-1", "1")),
        ("unknown entry", good.replace("R: ", "Q: ")),
        ("cost", good.replace("values: reward", "values: profit")),
        ("short row", good.replace("T: 0 : 1\n0 1", "T: 0 : 1\n0")),
        (
            "named states",
            good.replace("states: 2", "states: near far"),
        ),
    ];
    for (what, text) in bad {
        assert!(parse_cassandra(&text).is_err(), "{what} parsed");
    }
}

// ---------------------------------------------------------------------------------------------
// Policies.

/// A value printed with 6 significant digits, as C's `%g` (APPL's precision).
fn six_significant_digits(v: f64) -> String {
    if v == 0.0 {
        return "0".to_owned();
    }
    let scientific = format!("{v:.5e}");
    let (mantissa, exponent) = scientific.split_once('e').unwrap();
    let exponent: i32 = exponent.parse().unwrap();
    let trim = |s: &str| {
        if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.').to_owned()
        } else {
            s.to_owned()
        }
    };
    if (-5..6).contains(&exponent) {
        trim(&format!("{v:.*}", (5 - exponent).max(0) as usize))
    } else {
        format!("{}e{exponent:+03}", trim(mantissa))
    }
}

const QMDP_DISCOUNT: f64 = 0.98;

/// The QMDP vector of `action` on solver state `k`: `-(1 - γ^(1 + |d'|_1)) / (1 - γ)`, minus
/// the discounted steps if the source became visible after the move to `d'` (0 on found).
fn qmdp_value(grid: Grid, action: usize, k: usize) -> f64 {
    if k == FOUND_STATE {
        return 0.0;
    }
    let (nx, ny) = (i64::from(grid.nx()), i64::from(grid.ny()));
    let (dx, dy) = offset_of(grid, k);
    let (mx, my) = Action::ALL[action].delta();
    let (tx, ty) = (dx + i64::from(mx), dy + i64::from(my));
    let (tx, ty) = if tx.abs() > nx - 1 || ty.abs() > ny - 1 {
        (dx, dy)
    } else {
        (tx, ty)
    };
    let steps = 1 + (tx.abs() + ty.abs()) as i32;
    -(1.0 - QMDP_DISCOUNT.powi(steps)) / (1.0 - QMDP_DISCOUNT)
}

/// A `.policy` document as APPL writes it, with `vectors` given as `(action, body)` where body
/// is the element after the start tag's attributes.
fn policy_xml(vector_len: usize, vectors: &[String]) -> String {
    let mut xml = String::from(
        "<?xml version='1.0' encoding='ISO-8859-1'?>\n\
         <Policy version=\"0.1\" type=\"value\" model=\"isotropic-5x5.pomdp\" \
         xmlns:xsi=\"http://www.w3.org/2001/XMLSchema-instance\" \
         xsi:noNamespaceSchemaLocation=\"policyx.xsd\">\n",
    );
    xml.push_str(&format!(
        "<AlphaVector vectorLength=\"{vector_len}\" numObsValue=\"1\" numVectors=\"{}\">\n",
        vectors.len()
    ));
    for v in vectors {
        xml.push_str(v);
        xml.push('\n');
    }
    xml.push_str("</AlphaVector>\n</Policy>\n");
    xml
}

fn dense_vector(action: usize, values: &[f64]) -> String {
    let body: Vec<String> = values.iter().map(|&v| six_significant_digits(v)).collect();
    format!(
        "<Vector action=\"{action}\" obsValue=\"0\">{} </Vector>",
        body.join(" ")
    )
}

/// The QMDP policy of the 5x5 case: one vector per action, solver-ordered.
fn qmdp_policy_xml() -> String {
    let grid = isotropic_5x5().grid();
    let vectors: Vec<String> = (0..4)
        .map(|a| {
            let values: Vec<f64> = (0..grid.offsets())
                .map(|k| qmdp_value(grid, a, k))
                .collect();
            dense_vector(a, &values)
        })
        .collect();
    policy_xml(grid.offsets(), &vectors)
}

const QMDP_FIXTURE: &str = "policies/qmdp-5x5.policy";

#[test]
fn qmdp_fixture_is_what_its_generator_writes() {
    let path = fixtures_dir().join(QMDP_FIXTURE);
    let generated = qmdp_policy_xml();
    if std::env::var_os("PLUME_WRITE_FIXTURES").is_some() {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(&path, &generated).unwrap();
    }
    let stored =
        std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert!(
        stored == generated,
        "{} is stale: rerun with PLUME_WRITE_FIXTURES=1",
        path.display()
    );
}

#[test]
fn qmdp_policy_imports_into_the_agent_centred_layout() {
    let case = isotropic_5x5();
    let grid = case.grid();
    let xml = std::fs::read_to_string(fixtures_dir().join(QMDP_FIXTURE)).unwrap();
    let set = read_sarsop_policy(&xml, &case).unwrap();
    assert_eq!(set.vector_len, 81);
    assert_eq!(set.actions, vec![0, 1, 2, 3]);
    assert_eq!(set.vectors.len(), 4 * 81);
    let (nx, ny) = (i64::from(grid.nx()), i64::from(grid.ny()));
    for (v, &action) in set.actions.iter().enumerate() {
        for (i, &value) in set.vector(v).iter().enumerate() {
            // Agent-centred entry i holds d = agent - source = (nx-1 - ix, ny-1 - iy).
            let (ix, iy) = (i as i64 / (2 * ny - 1), i as i64 % (2 * ny - 1));
            let k = state_of(grid, nx - 1 - ix, ny - 1 - iy);
            let expected = qmdp_value(grid, usize::from(action), k);
            assert!(
                (f64::from(value) - expected).abs() <= POLICY_REL_TOL * expected.abs().max(1.0),
                "vector {v} entry {i}: {value} vs {expected}"
            );
        }
        // The centre (agent on the source) is the found state: value 0.
        assert_eq!(set.vector(v)[40], 0.0);
    }
}

/// A vector of 81 zeros but 12.3457 at solver state 16, which on the 5x5 grid is
/// `d = (1, -2)` (`kx = 1`, `ky = -2 mod 9 = 7`): the source one cell before the agent in x
/// and two after it in y. Agent-centred, that is `(nx-1 - 1) * 9 + (ny-1 + 2) = 33`.
const MARKER_STATE: usize = 16;
const MARKER_CENTRED: usize = 33;
const MARKER_VALUE: f32 = 12.3457;

fn marker_dense() -> String {
    let mut values = vec![0.0; 81];
    values[MARKER_STATE] = f64::from(MARKER_VALUE);
    dense_vector(2, &values)
}

fn check_marker(set: &AlphaVectorSet) {
    assert_eq!(set.actions, vec![2]);
    for (i, &value) in set.vector(0).iter().enumerate() {
        let expected = if i == MARKER_CENTRED {
            MARKER_VALUE
        } else {
            0.0
        };
        assert_eq!(value, expected, "entry {i}");
    }
}

#[test]
fn a_value_at_a_known_solver_state_lands_at_its_agent_centred_index() {
    let case = isotropic_5x5();
    assert_eq!(solver_state(case.grid(), MARKER_CENTRED), MARKER_STATE);
    check_marker(&read_sarsop_policy(&policy_xml(81, &[marker_dense()]), &case).unwrap());
    // The same as a sparse vector, attributes in another order, with comments and CRLFs.
    let sparse = "<SparseVector obsValue=\"0\" action=\"2\">\r\n<!-- one entry -->\
                  <Entry>16 12.3457</Entry>\r\n</SparseVector>"
        .to_owned();
    let xml = policy_xml(81, &[sparse]).replace(
        "<AlphaVector vectorLength=\"81\" numObsValue=\"1\" numVectors=\"1\">",
        "<AlphaVector numVectors=\"1\" vectorLength=\"81\">",
    );
    check_marker(&read_sarsop_policy(&xml, &case).unwrap());
    // No declaration at all.
    let bare = policy_xml(81, &[marker_dense()]);
    let bare = bare.split_once('\n').unwrap().1;
    check_marker(&read_sarsop_policy(bare, &case).unwrap());
}

#[test]
fn malformed_policies_are_errors() {
    let case = isotropic_5x5();
    let good = policy_xml(81, &[marker_dense()]);
    read_sarsop_policy(&good, &case).unwrap();
    let vector = marker_dense();
    let values = vector
        .split_once('>')
        .unwrap()
        .1
        .split_once(" </Vector>")
        .unwrap()
        .0
        .to_owned();
    let with_values = |replacement: &str| good.replace(&values, replacement);
    let cases: Vec<(&str, String, &str)> = vec![
        ("vectorLength of another grid", good.replace("vectorLength=\"81\"", "vectorLength=\"1369\""), "vectorLength"),
        ("more vectors than declared", good.replace(&vector, &format!("{vector}\n{vector}")), "numVectors"),
        ("fewer vectors than declared", good.replace("numVectors=\"1\"", "numVectors=\"2\""), "numVectors"),
        ("no vectors", policy_xml(81, &[]), "no alpha vector"),
        ("action 4", good.replace("action=\"2\"", "action=\"4\""), "action"),
        ("negative action", good.replace("action=\"2\"", "action=\"-1\""), "action"),
        ("no action", good.replace("action=\"2\" ", ""), "action"),
        ("no obsValue", good.replace(" obsValue=\"0\"", ""), "obsValue"),
        ("observed state", good.replace(" obsValue=\"0\"", " obsValue=\"1\""), "obsValue"),
        ("short row", with_values(&values[2..]), "80 values"),
        ("long row", with_values(&format!("{values} 0")), "82 values"),
        ("not a number", with_values(&values.replacen('0', "zero", 1)), "not a number"),
        ("nan", with_values(&values.replacen('0', "nan", 1)), "finite"),
        ("infinite", with_values(&values.replacen('0', "inf", 1)), "finite"),
        ("beyond f32", with_values(&values.replacen('0', "1e39", 1)), "finite"),
        ("no vectorLength", good.replace("vectorLength=\"81\" ", ""), "vectorLength"),
        ("no numVectors", good.replace(" numVectors=\"1\"", ""), "numVectors"),
        ("two observed values", good.replace("numObsValue=\"1\"", "numObsValue=\"2\""), "numObsValue"),
        ("no AlphaVector", good.replace("<AlphaVector", "<Alpha").replace("</AlphaVector>", "</Alpha>"), "AlphaVector"),
        ("not a policy", good.replace("Policy", "Plan"), "Policy"),
        ("not a value policy", good.replace("type=\"value\"", "type=\"action\""), "value"),
        ("truncated", good[..good.find(" </Vector>").unwrap()].to_owned(), "ends"),
        ("mismatched end tag", good.replace("</Vector>", "</SparseVector>"), "XML"),
        ("child in a vector", good.replace(" </Vector>", "<b/></Vector>"), "inside"),
        ("stray text", good.replace("</AlphaVector>", "garbage</AlphaVector>"), "text"),
        ("two AlphaVectors", good.replace("</AlphaVector>", "</AlphaVector><AlphaVector/>"), "one <AlphaVector>"),
        ("empty document", String::new(), "empty"),
        ("sparse index past the end", policy_xml(81, &["<SparseVector action=\"0\" obsValue=\"0\"><Entry>81 1</Entry></SparseVector>".into()]), "past"),
        ("sparse index twice", policy_xml(81, &["<SparseVector action=\"0\" obsValue=\"0\"><Entry>3 1</Entry><Entry>3 2</Entry></SparseVector>".into()]), "twice"),
        ("sparse entry without value", policy_xml(81, &["<SparseVector action=\"0\" obsValue=\"0\"><Entry>3</Entry></SparseVector>".into()]), "index value"),
        ("unknown element", policy_xml(81, &["<Matrix action=\"0\" obsValue=\"0\"/>".into()]), "Matrix"),
    ];
    for (what, xml, needle) in cases {
        match read_sarsop_policy(&xml, &case) {
            Ok(set) => panic!("{what}: accepted ({} vectors)", set.len()),
            Err(e) => {
                let message = e.report().to_string();
                assert!(
                    message.contains(needle),
                    "{what}: {message:?} lacks {needle:?}"
                );
            }
        }
    }
    // An empty sparse vector is all zeros, not an error.
    let zeros = policy_xml(81, &["<SparseVector action=\"1\" obsValue=\"0\"/>".into()]);
    let set = read_sarsop_policy(&zeros, &case).unwrap();
    assert!(set.vector(0).iter().all(|&v| v == 0.0));
}
