//! mib-view (work in progress).
