//! The one-line form of a command-line error, shared by every binary of the workspace
//! (`balanced`'s tools, the plant, a driver built on this crate) so that each prints a usage
//! error the same way: one line naming the flag, the value and the reason, never a screen of
//! help, never a backtrace. Text in, text out, so a driver can use it with any parser; the
//! `clap` feature adds `clap_error_line`, the whole rule for the workspace's clap binaries.

/// The first non-empty line of a parser's rendered error, without its `error: ` prefix: clap
/// puts the flag, the value and the reason there, and the usage and hints below it. A line
/// that ends in a colon introduces a list (clap's "the following required arguments were not
/// provided:" and the indented flags under it), which is joined on, so the flags are named.
pub fn first_error_line(rendered: &str) -> String {
    let mut lines = rendered.lines().skip_while(|l| l.trim().is_empty());
    let first = lines.next().unwrap_or("invalid command line");
    let first = first.strip_prefix("error: ").unwrap_or(first);
    if !first.ends_with(':') {
        return first.to_owned();
    }
    let items: Vec<&str> = lines
        .take_while(|l| l.starts_with(char::is_whitespace) && !l.trim().is_empty())
        .map(str::trim)
        .collect();
    if items.is_empty() {
        return first.to_owned();
    }
    format!("{first} {}", items.join(", "))
}

/// What a clap binary does with a parse error: help and version (and the help a bare command
/// prints) go to stdout with clap's own exit, as clap does; anything else comes back as one
/// line, `… (see PROGRAM --help)`, for the caller to print and exit 2 with.
#[cfg(feature = "clap")]
pub fn clap_error_line(err: clap::Error, program: &str) -> String {
    if !err.use_stderr()
        || err.kind() == clap::error::ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand
    {
        // clap swallows a broken pipe here and exits 0 for help, 2 for the bare case.
        err.exit();
    }
    let rendered = err.to_string();
    format!("{} (see {program} --help)", first_error_line(&rendered))
}

/// `--ipc-prefix P` and `--ipc-root DIR`, the two flags every process that reaches a robot
/// takes, spelled and checked once (`#[command(flatten)]` them). They must match the
/// daemon's `ipc.prefix` and `ipc.root_path`: processes see each other only when both do.
#[cfg(feature = "clap")]
#[derive(clap::Args, Debug, Clone, PartialEq, Eq)]
pub struct IpcArgs {
    /// iceoryx2 file prefix; must match the daemon's `ipc.prefix`.
    #[arg(long, value_name = "P", default_value = crate::IpcSettings::DEFAULT_PREFIX)]
    pub ipc_prefix: String,
    /// iceoryx2 root directory (absolute); must match the daemon's `ipc.root_path`.
    #[arg(long, value_name = "DIR")]
    pub ipc_root: Option<std::path::PathBuf>,
}

#[cfg(feature = "clap")]
impl IpcArgs {
    /// The settings these flags name.
    pub fn settings(&self) -> crate::IpcSettings {
        crate::IpcSettings {
            root_path: self.ipc_root.clone(),
            prefix: self.ipc_prefix.clone(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_line_without_its_prefix() {
        let rendered = "\nerror: invalid value 'x' for '--duration <S>': not a number\n\n\
                        Usage: balance-plant [OPTIONS]\n";
        assert_eq!(
            first_error_line(rendered),
            "invalid value 'x' for '--duration <S>': not a number"
        );
        assert_eq!(first_error_line(""), "invalid command line");
    }

    #[test]
    fn a_list_under_the_first_line_is_joined_on() {
        let rendered = "error: the following required arguments were not provided:\n  \
                        --rt-priority <N>\n  --scenario <FILE>\n\nUsage: x --cpu <N>\n";
        assert_eq!(
            first_error_line(rendered),
            "the following required arguments were not provided: --rt-priority <N>, \
             --scenario <FILE>"
        );
    }
}
