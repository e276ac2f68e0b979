"""Per-frame pipeline compute against SPEC §8's targets: see circumsense.bench (also `circumsense bench`)."""

from circumsense.bench import main

if __name__ == "__main__":
    main()
