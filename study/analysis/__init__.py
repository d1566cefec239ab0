"""Analysis of what experiments logged: outcomes, statistics, instruction effects, population summaries, figures and reports."""
