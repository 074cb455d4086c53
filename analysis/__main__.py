"""`python -m analysis SOURCE... --out DIR`: table, verdicts and figures of sweep rows."""

from .aggregate import main

if __name__ == "__main__":
    main()
