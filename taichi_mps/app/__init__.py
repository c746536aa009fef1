"""The application: the command line and its front ends (run, render, plot, bench,
validate), the run loop and its outputs.  Nothing below imports from here."""
