//! The library's error type. Every variant names the problem in words a user can act on.

use thiserror::Error;

/// Errors raised by scene loading, validation, simulation and output.
#[derive(Debug, Error)]
pub enum Error {
    /// The scene file is not valid TOML or does not match the schema (unknown key, wrong
    /// type). The message carries the line and column from the TOML parser.
    #[error("scene {source_name}: {message}")]
    SceneParse {
        /// Where the scene came from (a path, or `<default>`).
        source_name: String,
        /// The parser's message, including line and column.
        message: String,
    },

    /// The scene parsed but a value is not acceptable (non-positive mass, NaN, ...).
    #[error("invalid scene: {field}: {message}")]
    Invalid {
        /// The offending key, as a dotted path (`object.mass`, `tool[0].keyframes`).
        field: String,
        /// What is wrong with it and what is allowed.
        message: String,
    },

    /// The lattice would need more memory than the stated budget.
    #[error(
        "lattice too large: {nodes} nodes and {links} links need about {}, over the memory \
         budget of {} (set simulation.memory_budget in bytes to raise it, or use fewer \
         divisions)",
        mib_text(*needed_mib),
        mib_text(*budget_mib)
    )]
    TooLarge {
        /// Number of mass points.
        nodes: u64,
        /// Number of links.
        links: u64,
        /// Estimated memory, MiB.
        needed_mib: f64,
        /// Allowed memory, MiB.
        budget_mib: f64,
    },

    /// The time integration blew up; nothing past the last good sample was written.
    #[error(
        "simulation diverged at step {step} (t = {time_s:.6} s): {what}. \
         Try a smaller dt (now {dt_s:e} s) or more substeps (simulation.substeps)"
    )]
    Diverged {
        /// Step counter (0-based) at which divergence was detected.
        step: u64,
        /// Simulated time at detection, s.
        time_s: f64,
        /// What was detected (NaN, runaway displacement ...).
        what: String,
        /// The integration step in use, s.
        dt_s: f64,
    },

    /// The object moved off as a whole, hardly deformed (a free fall, a throw): the
    /// model's physics, not a numerical blow-up; the run stops there, since positions so
    /// far from the origin lose precision.
    #[error(
        "the object left its place at t = {time_s:.3} s: {what}. This is the model's \
         physics, not a numerical divergence; the run stops here"
    )]
    LeftPlace {
        /// Simulated time at detection, s.
        time_s: f64,
        /// What happened and what would hold the object.
        what: String,
    },

    /// No GPU adapter matched the request (none at all, or none with the name asked for).
    #[error("no GPU adapter: {0}")]
    NoAdapter(String),

    /// No display to open a window on.
    #[error("view: {0}")]
    NoDisplay(String),

    /// The lattice does not fit the GPU adapter's limits.
    #[error(
        "lattice too large for the GPU adapter {adapter}: {what}. The largest lattice that \
         fits has about {max_nodes} nodes (a cube of {max_cube_divisions} divisions per axis \
         with this neighbourhood); use fewer divisions or --backend cpu"
    )]
    TooLargeForGpu {
        /// The adapter's name.
        adapter: String,
        /// Which limit is exceeded, with the numbers.
        what: String,
        /// Largest node count that fits.
        max_nodes: u64,
        /// Divisions per axis of the largest cube that fits.
        max_cube_divisions: u64,
    },

    /// The GPU reported an error (validation, out of memory, device lost).
    #[error("GPU error: {0}")]
    Gpu(String),

    /// A tool's mesh file cannot be used (not STL, broken, not watertight).
    #[error("tool mesh {path}: {message}")]
    Mesh {
        /// The mesh file.
        path: String,
        /// What is wrong with it.
        message: String,
    },

    /// A haptic device could not be opened or reported an error.
    #[error("haptic device: {0}")]
    Device(String),

    /// Reading or writing a file failed. The OS error is in the message (and not also a
    /// `source`, which would print it twice in a chain).
    #[error("{path}: {error}")]
    Io {
        /// The file concerned.
        path: String,
        /// The underlying error.
        error: std::io::Error,
    },

    /// A data file (a measured force CSV, a trajectory) is malformed or unreadable.
    #[error("{path}: {message}")]
    Data {
        /// The file concerned.
        path: String,
        /// What is wrong, with the line where it is known.
        message: String,
    },

    /// A command-line option or library setting (not a scene key) is out of range.
    #[error("{option}: {message}")]
    BadOption {
        /// The option, e.g. `synth --rate`.
        option: String,
        /// What is wrong and what would do.
        message: String,
    },
    /// The run was asked to stop (a signal: Ctrl-C, SIGTERM, SIGHUP) and stopped at a
    /// sample boundary; everything delivered before it is complete.
    #[error("stopped by a signal at t = {time_s} s")]
    Interrupted {
        /// Simulated time of the last sample delivered, s.
        time_s: f64,
    },
    /// Writing an output (CSV, VTK, plot) failed for a reason other than plain I/O.
    #[error("output {path}: {message}")]
    Output {
        /// The file concerned.
        path: String,
        /// What went wrong.
        message: String,
    },
}

/// Shorthand result type.
pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    /// An [`Error::Invalid`] for `field`.
    pub fn invalid(field: impl Into<String>, message: impl Into<String>) -> Self {
        Error::Invalid {
            field: escape_controls(&field.into()),
            message: escape_controls(&compact_numbers(&message.into())),
        }
    }

    /// An [`Error::Io`] for `path`.
    pub fn io(path: impl AsRef<std::path::Path>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.as_ref().display().to_string(),
            error: source,
        }
    }
}

/// A size given in MiB as text: TiB from 1 TiB up, GiB from 1 GiB, MiB from 0.1 MiB,
/// KiB or bytes below (never "0.0 MiB", never a 13-digit MiB count).
pub fn mib_text(mib: f64) -> String {
    let bytes = mib * 1048576.0;
    if mib >= 1048576.0 {
        format!("{:.1} TiB", mib / 1048576.0)
    } else if mib >= 1024.0 {
        format!("{:.1} GiB", mib / 1024.0)
    } else if mib >= 0.1 {
        format!("{mib:.1} MiB")
    } else if bytes >= 1024.0 {
        format!("{:.1} KiB", bytes / 1024.0)
    } else {
        format!("{bytes:.0} bytes")
    }
}

/// `text` with every control character but newline and tab written as an escape
/// (`\u{1b}`), so that a message never drives the terminal it is printed on.
pub fn escape_controls(text: &str) -> String {
    text.chars()
        .map(|c| {
            if c.is_control() && c != '\n' && c != '\t' {
                c.escape_unicode().to_string()
            } else {
                c.to_string()
            }
        })
        .collect()
}

/// `text` with every decimal number of more than 24 characters (an f64 printed with all
/// its digits, e.g. `1e-300` as 300 zeros) written with an exponent instead.
pub fn compact_numbers(text: &str) -> String {
    let b = text.as_bytes();
    let mut out = String::with_capacity(text.len());
    let mut i = 0;
    while i < b.len() {
        let starts =
            b[i].is_ascii_digit() || (b[i] == b'-' && b.get(i + 1).is_some_and(u8::is_ascii_digit));
        let after_word = i > 0 && (b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'_');
        if starts && !after_word {
            let mut j = i + 1;
            while j < b.len() && (b[j].is_ascii_digit() || b[j] == b'.') {
                j += 1;
            }
            let token = &text[i..j];
            match token.parse::<f64>() {
                Ok(v) if token.len() > 24 => out.push_str(&format!("{v:e}")),
                _ => out.push_str(token),
            }
            i = j;
        } else {
            let c = text[i..].chars().next().expect("in bounds");
            out.push(c);
            i += c.len_utf8();
        }
    }
    out
}

#[cfg(test)]
mod tests {
    #[test]
    fn long_numbers_get_an_exponent() {
        let tiny = format!("the x edge is {} m", -1e-300);
        assert_eq!(super::compact_numbers(&tiny), "the x edge is -1e-300 m");
        let huge = format!("{} s", 1e300);
        assert_eq!(super::compact_numbers(&huge), "1e300 s");
        let plain = "tool[1] (p2).keyframes[3]: 0.25 s, 3.0000000000000004e-9 s";
        assert_eq!(super::compact_numbers(plain), plain);
    }
}
