//! Rendering of results (SVG plots, CSV): pure functions returning strings.
