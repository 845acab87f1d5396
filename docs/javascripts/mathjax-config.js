// MathJax 2 typesets the \( \) and \[ \] spans that pymdownx.arithmatex (generic) writes.
// The offline copy ships the STIX-Web fonts only: without naming them, the HTML-CSS output
// looks for the TeX fonts and fails on stretched delimiters such as \Big( ("Math Processing Error").
window.MathJax = {
  tex2jax: { inlineMath: [["\\(", "\\)"]], displayMath: [["\\[", "\\]"]], processEscapes: true,
             processClass: "arithmatex", ignoreClass: ".*" },
  "HTML-CSS": { availableFonts: ["STIX-Web"], preferredFont: "STIX-Web", webFont: "STIX-Web", imageFont: null },
  SVG: { font: "STIX-Web" },
  showMathMenu: false,
  messageStyle: "none"
};
