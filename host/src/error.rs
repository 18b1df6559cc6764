//! What the trainer's and the bridge's typed errors share.

/// An error and its sources, outermost first, joined by `: ` on one line (as `anyhow` prints
/// `{:#}`): what a user reads, and what tests match.
#[derive(Clone, Copy, Debug)]
pub struct ErrorChain<'e>(pub &'e (dyn std::error::Error + 'static));

impl std::fmt::Display for ErrorChain<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.0)?;
        let mut source = self.0.source();
        while let Some(e) = source {
            write!(f, ": {e}")?;
            source = e.source();
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_chain_reads_outermost_first() {
        let e =
            crate::fs::check_output(std::path::Path::new("/nonexistent/dir/out.png")).unwrap_err();
        let chain = ErrorChain(&e).to_string();
        let source = std::error::Error::source(&e).unwrap().to_string();
        assert_eq!(chain, format!("writing /nonexistent/dir/out.png: {source}"));
    }
}
