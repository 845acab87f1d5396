// MathJax 2 typesets the \( \) and \[ \] spans that pymdownx.arithmatex (generic) writes.
window.MathJax = {
  tex2jax: { inlineMath: [["\\(", "\\)"]], displayMath: [["\\[", "\\]"]], processEscapes: true,
             processClass: "arithmatex", ignoreClass: ".*" },
  showMathMenu: false,
  messageStyle: "none"
};
