"""``python -m laviplan.cli`` (what ``accelerate launch -m laviplan.cli ...`` runs)."""

from laviplan.cli import main

if __name__ == "__main__":
    main()
