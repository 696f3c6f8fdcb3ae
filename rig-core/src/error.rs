//! [`Cause`]: an underlying error kept as a value.
//!
//! The rig's error enums name what was being done (domain, topic, stage) and keep the error
//! that caused it as their `#[source]`, never as a string: a caller can walk
//! [`std::error::Error::source`] and downcast to the library's own type (an iceoryx2
//! `PublisherCreateError`, an `std::io::Error`) to tell causes apart. A plain `String` field
//! is kept only where there is no underlying error, for a sentence that says which rule a
//! value broke.

/// An underlying error of any type, as a value (`#[source]` of the rig's error enums).
pub type Cause = Box<dyn std::error::Error + Send + Sync + 'static>;

/// Boxes `e` as a [`Cause`].
pub fn cause(e: impl std::error::Error + Send + Sync + 'static) -> Cause {
    Box::new(e)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, thiserror::Error)]
    #[error("open failed while {stage}")]
    struct Wrapper {
        stage: &'static str,
        #[source]
        source: Cause,
    }

    #[test]
    fn a_cause_can_be_downcast_to_its_own_type() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "no such file");
        let w = Wrapper {
            stage: "x",
            source: cause(io),
        };
        let src = std::error::Error::source(&w).map(|s| s.downcast_ref::<std::io::Error>());
        assert_eq!(
            src.flatten().map(|e| e.kind()),
            Some(std::io::ErrorKind::NotFound)
        );
    }
}
