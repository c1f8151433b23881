"""The N-CPG FMU on its own: the paper's Fig. 3-5 (`robofish plot cpg`) and the fit of the
constraint function CF(omega) (`robofish cpg fit-cf`)."""
