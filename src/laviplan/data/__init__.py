"""Datasets: ROADWork and CODA-LM loaders, LaViPlan splits, prompts, BEV scenes, generators.

Submodules are imported explicitly (``from laviplan.data.roadwork import load_roadwork``); this
package imports nothing, so that loading one dataset never pulls in another's dependencies.
"""
