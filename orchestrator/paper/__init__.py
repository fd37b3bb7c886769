"""The paper's Section V reproduced: Table I, Figs. 3-11 and report.md."""
