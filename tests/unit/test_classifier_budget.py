"""The classifier's memory and operation accounting (what ``cdc-sil budget`` prints)."""

from __future__ import annotations

from ecu.classifier.budget import SHARED_RAM, SHARED_ROM, memory_bytes, operations
from ecu.classifier.config import ClassifierConfig, band_plan, default_config

CFG = ClassifierConfig()


def test_memory_and_operations_budget(synth_tables) -> None:
    mem = memory_bytes(CFG, synth_tables)
    assert mem["ram"] == sum(mem["ram_detail"].values()) <= 20 * 1024
    assert mem["rom"] == sum(mem["rom_detail"].values()) <= 40 * 1024
    assert mem["rom_detail"]["transfer_tables"] == synth_tables.rom_bytes("axle")
    # the ring holds k_max spectra of every fitted bin (uint32) plus 8 bytes of bookkeeping
    nbins = max(b.bin_hi for b in band_plan(CFG)) - CFG.fit_min_bin + 1
    assert mem["ram_detail"]["spectrum_ring"] == CFG.k_max * (4 * nbins + 8) + 8    # + the half-segment mask
    shared = memory_bytes(CFG, synth_tables, shared=True)
    assert set(mem["ram_detail"]) - set(shared["ram_detail"]) == set(SHARED_RAM)
    assert set(mem["rom_detail"]) - set(shared["rom_detail"]) == set(SHARED_ROM)
    ops = operations(CFG)
    assert ops["per_segment"] == sum(ops["per_segment_by_stage"].values())
    assert ops["per_hop"] == ops["per_segment"] + ops["per_evaluation"]
    assert ops["per_window_at_50kmh"] > ops["per_hop"]


def test_without_tables_the_band_plan_sizes_the_h_rom() -> None:
    cfg = default_config("body")
    want = sum(2 * 8 * (b.bin_hi - b.bin_lo + 1) for b in band_plan(cfg))
    assert memory_bytes(cfg)["rom_detail"]["transfer_tables"] == want
