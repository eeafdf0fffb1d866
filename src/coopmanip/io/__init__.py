"""Reading and writing results: run directories (:mod:`coopmanip.io.rundir`), exports."""
