"""`railsweep paper`: the paper's studies, findings, figures and report."""
