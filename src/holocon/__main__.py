"""`python -m holocon` runs the command-line tool."""

from holocon.cli import main

main()
