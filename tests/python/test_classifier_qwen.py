"""The Qwen2.5-VL backend on a tiny randomly initialised Qwen2_5_VLForConditionalGeneration built here.

Same model class, LoRA targets, input adapter, head, loss, save and load as the 3B checkpoint; the
configuration is two text layers (hidden 64), a two-block vision tower (patch 8) and a word-level
tokenizer built with `tokenizers` from the prompt's own words.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import torch

transformers = pytest.importorskip("transformers")
pytest.importorskip("peft")

from vlpr_bridge import dataset  # noqa: E402
from vlpr_bridge.classifier import load_classifier, qwen  # noqa: E402
from vlpr_bridge.classifier.loss import LossWeights, procedural_loss  # noqa: E402

SPECIAL = ["<|endoftext|>", "<|im_start|>", "<|im_end|>", "<|vision_start|>", "<|vision_end|>", "<|image_pad|>", "<|video_pad|>"]


def build_tiny(folder: Path) -> Path:
    from tokenizers import Tokenizer, models, pre_tokenizers
    from transformers import PreTrainedTokenizerFast, Qwen2_5_VLConfig, Qwen2_5_VLForConditionalGeneration

    pre = pre_tokenizers.Sequence([pre_tokenizers.WhitespaceSplit(), pre_tokenizers.Digits(individual_digits=True),
                                   pre_tokenizers.Punctuation()])
    text = re.sub(r"<\|[a-z_]+\|>", " ", qwen.PROMPT + qwen.CHAT) + " 0123456789 . - , [ ]"
    words = sorted({w for w, _ in pre.pre_tokenize_str(text)})
    vocab = {t: i for i, t in enumerate(SPECIAL + ["<unk>"] + words)}
    tk = Tokenizer(models.WordLevel(vocab=vocab, unk_token="<unk>"))
    tk.pre_tokenizer = pre
    tok = PreTrainedTokenizerFast(tokenizer_object=tk, unk_token="<unk>", pad_token="<|endoftext|>", eos_token="<|im_end|>",
                                  additional_special_tokens=SPECIAL[1:])
    cfg = Qwen2_5_VLConfig(
        text_config=dict(vocab_size=len(vocab), hidden_size=64, intermediate_size=128, num_hidden_layers=2, num_attention_heads=4,
                         num_key_value_heads=2, max_position_embeddings=1024,
                         rope_parameters={"rope_type": "default", "rope_theta": 10000.0, "mrope_section": [2, 3, 3]},
                         bos_token_id=None, eos_token_id=vocab["<|im_end|>"], pad_token_id=0),
        vision_config=dict(depth=2, hidden_size=32, intermediate_size=64, num_heads=2, patch_size=8, spatial_merge_size=2,
                           temporal_patch_size=2, window_size=32, out_hidden_size=64, fullatt_block_indexes=[1]),
        image_token_id=vocab["<|image_pad|>"], video_token_id=vocab["<|video_pad|>"],
        vision_start_token_id=vocab["<|vision_start|>"], vision_end_token_id=vocab["<|vision_end|>"])
    torch.manual_seed(0)
    Qwen2_5_VLForConditionalGeneration(cfg).save_pretrained(str(folder))
    tok.save_pretrained(str(folder))
    return folder


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build_tiny(tmp_path_factory.mktemp("tiny-qwen"))


@pytest.fixture(scope="module")
def data() -> dataset.Dataset:
    return dataset.Dataset(dataset.concat(list(dataset.record_episodes(range(2), seed=4, max_steps=6))))


def _batch(ds: dataset.Dataset) -> np.ndarray:
    return np.arange(min(len(ds), 6))


def test_inputs_adapter_shapes(tiny: Path, data: dataset.Dataset) -> None:
    model, inputs = qwen.build(str(tiny), quantize="none", image_px=64)
    enc = inputs(data.inputs(np.arange(3)))
    assert enc["image_grid_thw"].tolist() == [[1, 8, 8]] * 3
    assert enc["pixel_values"].shape == (3 * 64, 3 * 2 * 8 * 8)
    image_id = inputs.tokenizer.convert_tokens_to_ids("<|image_pad|>")
    assert ((enc["input_ids"] == image_id).sum(dim=1) == 16).all()
    assert (enc["input_ids"] == inputs.tokenizer.convert_tokens_to_ids("<unk>")).sum() == 0
    # LoRA sits on the language model's seven projections only, not in the vision tower
    names = [n for n, _ in model.named_modules() if n.endswith("lora_A")]
    assert names and not any("visual" in n for n in names)
    assert {n.split(".")[-2] for n in names} == set(qwen.TARGET_MODULES)


def test_one_step_lowers_loss_and_round_trips(tiny: Path, data: dataset.Dataset, tmp_path: Path) -> None:
    model, inputs = qwen.build(str(tiny), quantize="none", image_px=64, seed=1)
    idx = _batch(data)
    enc = inputs(data.inputs(idx))
    lab = torch.as_tensor(data["oracle"][idx].astype(np.int64))
    ep = torch.as_tensor(data["episode"][idx].astype(np.int64))
    st = torch.as_tensor(data["step"][idx].astype(np.int64))
    w = LossWeights()
    opt = torch.optim.AdamW(qwen.trainable(model), lr=2e-3)
    model.eval()  # dropout off so the before/after comparison is exact
    before = procedural_loss(*model(enc), lab, ep, st, w)
    loss0 = float(before["loss"].detach())
    opt.zero_grad()
    before["loss"].backward()
    opt.step()
    with torch.no_grad():
        after = procedural_loss(*model(enc), lab, ep, st, w)
    assert float(after["loss"]) < loss0
    clf = qwen.QwenClassifier(model, inputs)
    p = clf(data.inputs(idx))
    out = qwen.save(model, inputs, tmp_path / "m", model_path=str(tiny), lora=qwen.LoraSettings())
    loaded = load_classifier(out)
    np.testing.assert_allclose(loaded(data.inputs(idx)), p, rtol=0, atol=1e-6)
    assert p.shape == (idx.size, 4) and np.allclose(p.sum(axis=1), 1.0)
