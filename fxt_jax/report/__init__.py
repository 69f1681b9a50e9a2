"""Figures, the files each command writes, and the paper's Section 4 reproduced."""
