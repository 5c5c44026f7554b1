//! Tessera's **report** (`tessera report`): what each strategy bought, drawn so a person can
//! check a spending decision by looking.
//!
//! # Design
//!
//! * **A pure rendering core.** Figures are computed from plain data ([`bev::BevScene`], …)
//!   and rendered to SVG and HTML strings; nothing here but the loading and writing edges
//!   touches a file.
//! * **Bird's-eye views are hand-written SVG** ([`bev`]): geometry in metres mapped by one
//!   projection, each shape one element, tested against the closed form.

pub mod bev;
