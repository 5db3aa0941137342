"""Reports a person looks at: a self-contained HTML file (plots embedded as SVG, no network) and
CSV tables."""
