//! The fixed searches the firmware runs, the same on the device and on the host: in the
//! default image one per policy kind, in the windy-rare image (feature `windy-rare`) one with
//! the bundled windy-rare set's `i8` copy. Each has a hidden source, hits drawn from the model
//! with a fixed generator, the policy's moves. Lines starting `R ` are results (moves, hits, a
//! checksum of the belief's bits), which must be identical on both; lines starting `I ` are
//! the device's instruction counts per span (reading or computing the likelihood tables,
//! policy-file validation, decision, belief update), which the host cannot give.

use core::fmt::Write;

use plume_runtime::belief::Belief;
use plume_runtime::case::{Case, Preset};
use plume_runtime::file::PolicyFile;
use plume_runtime::grid::Cell;
use plume_runtime::model::Likelihood;
use plume_runtime::model::table_file::read_table_file;
use plume_runtime::policy::{FilePolicy, Infotaxis, Policy};
use plume_runtime::prior::initial_belief;

/// What runs the searches provides: a line of output, and the instructions retired so far.
pub trait Board {
    /// Writes one line.
    fn line(&mut self, text: &str);
    /// What [`Board::instructions`] counts.
    fn unit(&self) -> &'static str;
    /// Instructions retired so far (or cycles, see [`Board::unit`]), if the board counts them.
    fn instructions(&mut self) -> Option<u64>;
}

/// A policy file in flash, aligned as the format's sections are.
#[repr(C, align(64))]
pub struct Aligned<const N: usize>(pub [u8; N]);

macro_rules! policy_file {
    ($path:literal) => {{
        const BYTES: &[u8] = include_bytes!($path);
        static FILE: Aligned<{ BYTES.len() }> = Aligned(*include_bytes!($path));
        &FILE.0
    }};
}

/// The largest case's grid: isotropic-small, 19 x 19, 3 hit values.
#[cfg(not(feature = "windy-rare"))]
pub const CELLS: usize = 19 * 19;
/// One likelihood table of the largest case.
#[cfg(not(feature = "windy-rare"))]
pub const TABLE: usize = Likelihood::<f32>::table_len_for(19, 19, 3);
/// Scratch of the largest policy: the 32-wide value network with D4 averaging (8 copies).
#[cfg(not(feature = "windy-rare"))]
pub const SCRATCH: usize = plume_runtime::policy::value_network_scratch_len(CELLS, 3, 8, 32);
/// Infotaxis's `ln Pr` table: isotropic-small's.
#[cfg(not(feature = "windy-rare"))]
pub const LOG_TABLE: usize = TABLE;

/// windy-rare's grid, 81 x 41, 2 hit values.
#[cfg(feature = "windy-rare")]
pub const CELLS: usize = 81 * 41;
/// windy-rare's likelihood table.
#[cfg(feature = "windy-rare")]
pub const TABLE: usize = Likelihood::<f32>::table_len_for(81, 41, 2);
/// The rank-56 set's scratch: the belief on the agent-centred rows and its 56 projections.
#[cfg(feature = "windy-rare")]
pub const SCRATCH: usize = plume_runtime::policy::alpha_scratch_len(81, 41, 2, false, 56);
/// No infotaxis in this image: no `ln Pr` table.
#[cfg(feature = "windy-rare")]
pub const LOG_TABLE: usize = 0;

/// Buffers the searches use, from static memory.
pub struct Buffers<'a> {
    /// `Pr(h | r)`.
    pub table: &'a mut [f32],
    /// `ln Pr(h | r)`, for infotaxis.
    pub log_table: &'a mut [f32],
    /// The belief.
    pub belief: &'a mut [f32],
    /// The policy's scratch.
    pub scratch: &'a mut [f32],
}

// The windy-rare image runs only a policy file.
#[cfg_attr(feature = "windy-rare", allow(dead_code))]
enum Kind {
    Infotaxis,
    File(&'static [u8]),
    /// A value-network file, deciding without averaging over its symmetry group.
    FileWithoutAveraging(&'static [u8]),
}

struct Scenario {
    name: &'static str,
    case: Case,
    /// The case's likelihood tables in flash, made by `plume export tables --precision f32
    /// --log`; `None`: computed at boot, where the flash has no room for them.
    tables: Option<&'static [u8]>,
    kind: Kind,
    source: Cell,
    seed: u32,
    /// Moves at most.
    max_steps: u32,
}

/// Runs every search, each line through `board`.
pub fn run_all(board: &mut impl Board, buffers: &mut Buffers<'_>) {
    let unit = board.unit();
    say(board, format_args!("I counts: {unit}"));
    for scenario in &scenarios() {
        if let Err(what) = run(board, scenario, buffers) {
            say(board, format_args!("R {} error {what}", scenario.name));
        }
    }
    say(board, format_args!("R done"));
}

/// The default image's searches: every policy kind on isotropic-small, infotaxis on a small
/// windy case.
#[cfg(not(feature = "windy-rare"))]
fn scenarios() -> [Scenario; 6] {
    use plume_runtime::case::NamedCase;

    /// `isotropic-small`'s tables, in flash.
    static ISOTROPIC_SMALL_TABLES: &[u8] =
        include_bytes!("../../fixtures/tables/isotropic-small-f32.lik");
    /// `windy-21x11`'s tables, in flash.
    static WINDY_21X11_TABLES: &[u8] = include_bytes!("../../fixtures/tables/windy-21x11-f32.lik");

    // The bundled 32x2 `i8` network, in flash once for the two searches that use it.
    let i8_network = policy_file!("../../fixtures/policies/dqn-isotropic-small-32x2-i8.plume");
    [
        Scenario {
            name: "infotaxis/isotropic-small",
            case: Preset::IsotropicSmall.case(),
            tables: Some(ISOTROPIC_SMALL_TABLES),
            kind: Kind::Infotaxis,
            source: Cell::new(11, 8),
            seed: 1,
            max_steps: 40,
        },
        Scenario {
            name: "infotaxis/windy-21x11",
            case: NamedCase::Windy21x11.case(),
            tables: Some(WINDY_21X11_TABLES),
            kind: Kind::Infotaxis,
            source: Cell::new(5, 6),
            seed: 2,
            max_steps: 40,
        },
        Scenario {
            name: "network-f32/isotropic-small",
            case: Preset::IsotropicSmall.case(),
            tables: Some(ISOTROPIC_SMALL_TABLES),
            kind: Kind::File(policy_file!(
                "../../fixtures/policies/dqn-isotropic-small-32x2.plume"
            )),
            source: Cell::new(11, 8),
            seed: 1,
            max_steps: 40,
        },
        Scenario {
            name: "network-i8/isotropic-small",
            case: Preset::IsotropicSmall.case(),
            tables: Some(ISOTROPIC_SMALL_TABLES),
            kind: Kind::File(i8_network),
            source: Cell::new(11, 8),
            seed: 1,
            max_steps: 40,
        },
        Scenario {
            name: "network-i8-no-averaging/isotropic-small",
            case: Preset::IsotropicSmall.case(),
            tables: Some(ISOTROPIC_SMALL_TABLES),
            kind: Kind::FileWithoutAveraging(i8_network),
            source: Cell::new(11, 8),
            seed: 1,
            max_steps: 40,
        },
        Scenario {
            name: "alpha-90/isotropic-small",
            case: Preset::IsotropicSmall.case(),
            tables: Some(ISOTROPIC_SMALL_TABLES),
            kind: Kind::File(policy_file!(
                "../../fixtures/policies/perseus-isotropic-small-90.plume"
            )),
            source: Cell::new(11, 8),
            seed: 1,
            max_steps: 40,
        },
    ]
}

/// The windy-rare image's search: the bundled rank-56 alpha-vector set's `i8` copy (919 kB,
/// most of the flash), the one policy there that beats infotaxis. Its tables (104 kB in `f32`)
/// would not fit beside it: they are computed at boot.
#[cfg(feature = "windy-rare")]
fn scenarios() -> [Scenario; 1] {
    [Scenario {
        name: "alpha-r56-i8/windy-rare",
        case: Preset::WindyRare.case(),
        tables: None,
        kind: Kind::File(policy_file!(
            "../../fixtures/policies/perseus-windy-rare-r56-i8.plume"
        )),
        source: Cell::new(47, 18),
        seed: 3,
        max_steps: 200,
    }]
}

/// Writes a formatted line through a fixed buffer (no heap).
fn say(board: &mut impl Board, args: core::fmt::Arguments<'_>) {
    let mut line = Line {
        bytes: [0; 160],
        len: 0,
    };
    // A line longer than the buffer is cut: the output stays bounded.
    let _ = line.write_fmt(args);
    board.line(line.as_str());
}

struct Line {
    bytes: [u8; 160],
    len: usize,
}

impl Line {
    fn as_str(&self) -> &str {
        core::str::from_utf8(&self.bytes[..self.len]).unwrap_or("<not UTF-8>")
    }
}

impl Write for Line {
    fn write_str(&mut self, s: &str) -> core::fmt::Result {
        let n = s.len().min(self.bytes.len() - self.len);
        self.bytes[self.len..self.len + n].copy_from_slice(&s.as_bytes()[..n]);
        self.len += n;
        Ok(())
    }
}

/// Instructions taken by `f`, and its result.
fn span<R>(board: &mut impl Board, f: impl FnOnce() -> R) -> (R, Option<u64>) {
    let start = board.instructions();
    let result = f();
    let end = board.instructions();
    (result, start.zip(end).map(|(a, b)| b.saturating_sub(a)))
}

/// Per-span statistics over a search.
#[derive(Default)]
struct Spans {
    count: u64,
    total: u64,
    max: u64,
}

impl Spans {
    fn add(&mut self, n: Option<u64>) {
        if let Some(n) = n {
            self.count += 1;
            self.total += n;
            self.max = self.max.max(n);
        }
    }

    fn mean(&self) -> u64 {
        self.total.checked_div(self.count).unwrap_or(0)
    }
}

/// FNV-1a over the bits of every probability of the belief.
fn checksum(belief: &Belief<'_, f32>) -> u32 {
    let mut hash = 0x811c_9dc5_u32;
    for p in belief.probabilities() {
        for byte in p.to_bits().to_le_bytes() {
            hash = (hash ^ u32::from(byte)).wrapping_mul(0x0100_0193);
        }
    }
    hash
}

/// A xorshift generator for the hits, the same on every target.
struct XorShift(u32);

impl XorShift {
    /// Uniform in `[0, 1)`, 24 bits.
    fn uniform(&mut self) -> f32 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 17;
        self.0 ^= self.0 << 5;
        (self.0 >> 8) as f32 / (1u32 << 24) as f32
    }
}

/// The tables computed at boot, in software double precision: only the windy-rare image,
/// whose flash has no room for them, does this (and `run-check` allows that image's soft-float
/// calls here, and only here).
#[cfg(feature = "windy-rare")]
#[inline(never)]
fn compute_tables<'a>(
    case: &Case,
    table: &'a mut [f32],
    log_table: Option<&'a mut [f32]>,
) -> Result<Likelihood<'a, f32>, ()> {
    match log_table {
        Some(log_table) => Likelihood::build_with_log(case, table, log_table),
        None => Likelihood::build(case, table),
    }
    .map_err(|_| ())
}

/// The default image has every table in flash: no software double precision to compute one.
#[cfg(not(feature = "windy-rare"))]
fn compute_tables<'a>(
    _case: &Case,
    _table: &'a mut [f32],
    _log_table: Option<&'a mut [f32]>,
) -> Result<Likelihood<'a, f32>, ()> {
    Err(())
}

fn run(
    board: &mut impl Board,
    scenario: &Scenario,
    buffers: &mut Buffers<'_>,
) -> Result<(), &'static str> {
    let name = scenario.name;
    let case = &scenario.case;
    let needs_log = matches!(scenario.kind, Kind::Infotaxis);
    // Tables from flash are checked (CRC, case, every distribution) rather than computed,
    // which is software double precision on this FPU; only an image without room for them
    // computes them.
    let (lik, tables_n) = span(board, || match scenario.tables {
        Some(file) => {
            let log_table = needs_log.then_some(&mut *buffers.log_table);
            read_table_file(case, file, buffers.table, log_table).map_err(|_| ())
        }
        None => compute_tables(
            case,
            buffers.table,
            needs_log.then_some(&mut *buffers.log_table),
        ),
    });
    let lik = lik.map_err(|_| "likelihood tables")?;
    let (file, validate_n) = match scenario.kind {
        Kind::Infotaxis => (None, None),
        Kind::File(bytes) | Kind::FileWithoutAveraging(bytes) => {
            let (file, n) = span(board, || PolicyFile::load(bytes, case));
            (Some(file.map_err(|_| "policy file")?), n)
        }
    };
    let mut belief = initial_belief(case, &lik, 1, buffers.belief).map_err(|_| "b0")?;
    let mut infotaxis;
    let mut network;
    let policy: &mut dyn Policy<f32> = match &file {
        None => {
            infotaxis = Infotaxis::new(lik, buffers.scratch).map_err(|_| "infotaxis")?;
            &mut infotaxis
        }
        Some(file) => {
            network = FilePolicy::new(file, lik, buffers.scratch).map_err(|_| "policy")?;
            network.set_averaging(!matches!(scenario.kind, Kind::FileWithoutAveraging(_)));
            &mut network
        }
    };
    say(
        board,
        format_args!(
            "R {name} start {} source {} b0 {:08x}",
            belief.agent(),
            scenario.source,
            checksum(&belief)
        ),
    );
    let mut rng = XorShift(0x9e37_79b9 ^ scenario.seed);
    let (mut decide, mut update) = (Spans::default(), Spans::default());
    let mut outcome = "gave up";
    for step in 1..=scenario.max_steps {
        let (action, n) = span(board, || policy.choose(&belief));
        decide.add(n);
        let action = action.map_err(|_| "decision")?;
        let cell = case.grid().step_or_stay(belief.agent(), action);
        if cell == scenario.source {
            say(board, format_args!("R {name} step {step} {action:?} found"));
            outcome = "found";
            break;
        }
        let probabilities = lik
            .hit_probabilities(cell, scenario.source)
            .ok_or("off grid")?;
        let u = rng.uniform();
        let mut hits = 0;
        let mut below = probabilities[0];
        while hits + 1 < case.hit_values() && u >= below {
            hits += 1;
            below += probabilities[hits];
        }
        let (observed, n) = span(board, || belief.observe(&lik, cell, hits));
        update.add(n);
        observed.map_err(|_| "update")?;
        say(
            board,
            format_args!(
                "R {name} step {step} {action:?} hits {hits} belief {:08x}",
                checksum(&belief)
            ),
        );
    }
    say(board, format_args!("R {name} {outcome}"));
    if tables_n.is_some() {
        say(
            board,
            format_args!(
                "I {name} tables {} validate {} decide mean {} max {} update mean {} max {}",
                tables_n.unwrap_or(0),
                validate_n.unwrap_or(0),
                decide.mean(),
                decide.max,
                update.mean(),
                update.max
            ),
        );
    }
    Ok(())
}
