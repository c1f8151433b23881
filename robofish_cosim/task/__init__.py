"""The paper's task, without FMUs (numpy only): constants (`paper`), objective (`objective`),
CPG command and its FMU inputs (`command`), swimming metrics (`metrics`), every period's
metrics at once (`period_metrics`)."""
