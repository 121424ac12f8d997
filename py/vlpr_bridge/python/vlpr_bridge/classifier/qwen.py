"""The paper's backend: Qwen2.5-VL-3B-Instruct with LoRA and a softmax head on a pooled hidden state.

``python -m vlpr_bridge.classifier train --backend qwen2.5-vl --model-path Qwen/Qwen2.5-VL-3B-Instruct
--data data/NAME --out models/NAME`` (a local folder works too). What it does:

- loads ``Qwen2_5_VLForConditionalGeneration`` from ``--model-path``; with CUDA and bitsandbytes
  present (``--quantize auto``, the default) in 4 bits (NF4, double quantisation, bf16 compute:
  QLoRA, ``peft.prepare_model_for_kbit_training``), else bf16 on CUDA or float32 on the CPU;
- LoRA (peft) on the language model's attention and MLP projections q_proj, k_proj, v_proj, o_proj,
  gate_proj, up_proj, down_proj (the vision tower's own MLP projections are left frozen), r 64,
  α 16, dropout 0.05;
- o_t becomes one user turn of the chat format: the tip crop as the image (upscaled to
  ``image_px``, a multiple of patch × merge = 28) and :func:`prompt_of` carrying s_pose, g_goal and
  s_geo as text;
- z_t = mean of the last hidden states over the attention mask, p = Softmax(W z_t + b) (a new
  ``Linear(hidden, 4)``), trained with the same loss as the compact model (:mod:`.loss`), AdamW with
  peak learning rate 2e-4 (one-cycle schedule), 3 epochs over the consecutive pairs.

Input adapter (:class:`QwenInputs`): the model inputs ``input_ids``, ``attention_mask``,
``pixel_values`` and ``image_grid_thw`` are built from the checkpoint's tokenizer and Qwen2-VL's image
processor (``Qwen2VLImageProcessorPil``, the same patchification as the official processor, which
needs no torchvision), with the chat template written out (``CHAT``): identical to what
``Qwen2_5_VLProcessor.apply_chat_template`` + ``__call__`` produce, without the processor class, so
the same code runs on the real checkpoint and on the tiny test configuration.

Saved: ``config.json`` (backend, ``model_path``, LoRA and prompt settings), ``adapter/`` (peft LoRA
weights) and ``head.safetensors``. Loading needs the base model at ``model_path`` again.
"""

from __future__ import annotations

import importlib.util
import json
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from vlpr_bridge import _native
from vlpr_bridge import layout as _layout
from vlpr_bridge.atomic import atomic_path, atomic_write_text
from vlpr_bridge.classifier.loss import LossWeights

PHASES = list(_native.PHASES)
TARGET_MODULES = ("q_proj", "k_proj", "v_proj", "o_proj", "gate_proj", "up_proj", "down_proj")
# LoRA only outside the vision tower (``visual``): a regex peft matches against the full module name.
TARGET_REGEX = r"^(?!.*visual).*\.(" + "|".join(TARGET_MODULES) + r")$"
CHAT = ("<|im_start|>system\nYou are a helpful assistant.<|im_end|>\n<|im_start|>user\n"
        "<|vision_start|>{image}<|vision_end|>{prompt}<|im_end|>\n<|im_start|>assistant\n")
PROMPT = ("Endovascular guidewire navigation. The image is the fluoroscopy crop around the guidewire tip. "
          "s_pose (tip position, tip direction, bend direction, inserted length, last action) = {s_pose} ; "
          "g_goal (target in the tip frame, distance) = {g_goal} ; "
          "s_geo (path curvature, lumen radius, next bifurcation, since last bifurcation, remaining path, "
          "tip angle, branches, deviation over radius) = {s_geo} . Which procedural state is this: cruise, bifurcation, retraction or final_align?")
PROMPT_VERSION = 1


def _nums(x: np.ndarray) -> str:
    return "[" + ", ".join(f"{float(v):.2f}" for v in np.asarray(x).reshape(-1)) + "]"


def prompt_of(s_pose: np.ndarray, g_goal: np.ndarray, s_geo: np.ndarray) -> str:
    """The text half of o_t."""
    return PROMPT.format(s_pose=_nums(s_pose), g_goal=_nums(g_goal), s_geo=_nums(s_geo))


@dataclass
class LoraSettings:
    r: int = 64
    alpha: int = 16
    dropout: float = 0.05


class QwenInputs:
    """Batch o_t → the model inputs (see the module docs)."""

    def __init__(self, tokenizer: Any, vision_config: Any, image_px: int = 112) -> None:
        from transformers.models.qwen2_vl.image_processing_pil_qwen2_vl import Qwen2VLImageProcessorPil

        self.tokenizer = tokenizer
        p, m = int(vision_config.patch_size), int(vision_config.spatial_merge_size)
        factor = p * m
        self.image_px = max(factor, int(round(image_px / factor)) * factor)
        self.merge = m
        self.image_processor = Qwen2VLImageProcessorPil(
            patch_size=p, temporal_patch_size=int(vision_config.temporal_patch_size), merge_size=m,
            min_pixels=self.image_px**2, max_pixels=self.image_px**2)

    def __call__(self, o: Mapping[str, Any]) -> dict[str, torch.Tensor]:
        from PIL import Image

        imgs = np.asarray(o["image"], np.uint8)
        if imgs.ndim == 2:
            imgs = imgs[None]
        n = imgs.shape[0]
        pil = [Image.fromarray(im).convert("RGB").resize((self.image_px, self.image_px), Image.BICUBIC) for im in imgs]
        vis = self.image_processor(images=pil, return_tensors="pt")
        grid = vis["image_grid_thw"]
        texts = []
        for i in range(n):
            k = int(grid[i].prod()) // (self.merge**2)
            texts.append(CHAT.format(image="<|image_pad|>" * k,
                                     prompt=prompt_of(np.asarray(o["s_pose"])[i], np.asarray(o["g_goal"])[i], np.asarray(o["s_geo"])[i])))
        enc = self.tokenizer(texts, padding=True, return_tensors="pt", add_special_tokens=False)
        return {"input_ids": enc["input_ids"], "attention_mask": enc["attention_mask"],
                "pixel_values": vis["pixel_values"], "image_grid_thw": grid}


class QwenPhaseModel(nn.Module):
    """Backbone (LoRA-wrapped) + masked mean pooling + Linear(hidden, 4)."""

    def __init__(self, backbone: nn.Module, hidden_size: int, n_classes: int = 4) -> None:
        super().__init__()
        self.backbone = backbone
        self.head = nn.Linear(hidden_size, n_classes)

    def _inner(self) -> nn.Module:
        b = self.backbone
        base = b.get_base_model() if hasattr(b, "get_base_model") else b
        return base.model  # Qwen2_5_VLModel: vision tower + language model, no LM head

    def forward(self, enc: Mapping[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        dev = self.head.weight.device
        enc = {k: v.to(dev) for k, v in enc.items()}
        out = self._inner()(input_ids=enc["input_ids"], attention_mask=enc["attention_mask"],
                            pixel_values=enc["pixel_values"], image_grid_thw=enc["image_grid_thw"])
        h = out.last_hidden_state.float()
        m = enc["attention_mask"].unsqueeze(-1).to(h.dtype)
        z = (h * m).sum(dim=1) / m.sum(dim=1).clamp(min=1.0)
        return self.head(z), z


def _quantized(quantize: str) -> bool:
    has = torch.cuda.is_available() and importlib.util.find_spec("bitsandbytes") is not None
    if quantize == "4bit" and not has:
        raise _native.InvalidConfig("--quantize 4bit needs CUDA and bitsandbytes")
    return quantize != "none" and has


def load_base(model_path: str, quantize: str = "auto") -> tuple[nn.Module, Any, bool]:
    """(model, tokenizer, quantized) from a local folder or a hub id."""
    from transformers import AutoTokenizer, Qwen2_5_VLForConditionalGeneration

    q = _quantized(quantize)
    kwargs: dict[str, Any] = {}
    if q:
        from transformers import BitsAndBytesConfig

        kwargs["quantization_config"] = BitsAndBytesConfig(load_in_4bit=True, bnb_4bit_quant_type="nf4",
                                                           bnb_4bit_use_double_quant=True, bnb_4bit_compute_dtype=torch.bfloat16)
        kwargs["device_map"] = {"": 0}
    else:
        kwargs["dtype"] = torch.bfloat16 if torch.cuda.is_available() else torch.float32
    model = Qwen2_5_VLForConditionalGeneration.from_pretrained(model_path, **kwargs)
    if not q and torch.cuda.is_available():
        model = model.cuda()
    tok = AutoTokenizer.from_pretrained(model_path)
    if tok.pad_token is None:
        tok.pad_token = tok.eos_token
    return model, tok, q


def build(model_path: str, *, quantize: str = "auto", lora: LoraSettings | None = None, seed: int = 0,
          image_px: int = 112) -> tuple[QwenPhaseModel, QwenInputs]:
    """A trainable model: base + fresh LoRA adapters + a fresh head."""
    from peft import LoraConfig, get_peft_model, prepare_model_for_kbit_training

    lora = lora or LoraSettings()
    base, tok, q = load_base(model_path, quantize)
    if q:
        base = prepare_model_for_kbit_training(base)
    cfg = LoraConfig(r=lora.r, lora_alpha=lora.alpha, lora_dropout=lora.dropout, target_modules=TARGET_REGEX, bias="none")
    torch.manual_seed(seed)
    peft_model = get_peft_model(base, cfg)
    model = QwenPhaseModel(peft_model, int(base.config.text_config.hidden_size))
    model.head.to(next(p for p in peft_model.parameters()).device)
    return model, QwenInputs(tok, base.config.vision_config, image_px)


class QwenClassifier:
    """Callable batch o_t → p(g | o_t) float64 [N, 4] (inference in chunks of ``batch``)."""

    history = 0

    def __init__(self, model: QwenPhaseModel, inputs: QwenInputs, meta: dict[str, Any] | None = None, batch: int = 16) -> None:
        self.model, self.inputs, self.meta, self.batch = model, inputs, meta or {}, batch

    @torch.inference_mode()
    def __call__(self, o: Mapping[str, Any]) -> np.ndarray:
        self.model.eval()
        n = np.asarray(o["image"]).reshape(-1, *np.asarray(o["image"]).shape[-2:]).shape[0]
        out = []
        for i in range(0, n, self.batch):
            part = {k: np.asarray(o[k])[i:i + self.batch] for k in ("image", "s_pose", "g_goal", "s_geo")}
            logits, _ = self.model(self.inputs(part))
            out.append(torch.softmax(logits.double(), dim=-1).cpu().numpy())
        return np.concatenate(out)


def trainable(model: QwenPhaseModel) -> list[nn.Parameter]:
    return [p for p in model.parameters() if p.requires_grad]


def save(model: QwenPhaseModel, inputs: QwenInputs, out: str | Path, *, model_path: str, lora: LoraSettings, **meta: Any) -> Path:
    from safetensors.torch import save_file

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    model.backbone.save_pretrained(str(out / "adapter"))
    with atomic_path(out / "head.safetensors") as tmp:
        save_file({k: v.detach().float().cpu().contiguous() for k, v in model.head.state_dict().items()}, str(tmp))
    cfg = {"backend": "qwen2.5-vl", "format_version": 1, "phases": PHASES, "layout": _layout.CLASSIFIER,
           "layout_version": _layout.version(_layout.CLASSIFIER), "model_path": str(model_path), "lora": asdict(lora), "target_modules": list(TARGET_MODULES),
           "prompt_version": PROMPT_VERSION, "image_px": inputs.image_px,
           "hidden_size": int(model.head.in_features), **meta}
    atomic_write_text(out / "config.json", json.dumps(cfg, indent=1, default=str) + "\n")
    return out


def load(path: str | Path, *, quantize: str = "auto", model_path: str | None = None) -> QwenClassifier:
    """A saved adapter + head on its base model (``model_path`` overrides the stored one)."""
    from peft import PeftModel
    from safetensors.torch import load_file

    path = Path(path)
    cfg = json.loads((path / "config.json").read_text())
    if cfg.get("backend") != "qwen2.5-vl":
        raise _native.InvalidConfig(f"{path}: backend {cfg.get('backend')!r} is not 'qwen2.5-vl'")
    _layout.check(cfg.get("layout_version"), _layout.CLASSIFIER, path=path)
    base, tok, _ = load_base(model_path or cfg["model_path"], quantize)
    peft_model = PeftModel.from_pretrained(base, str(path / "adapter"))
    model = QwenPhaseModel(peft_model, int(cfg["hidden_size"]))
    model.head.load_state_dict(load_file(str(path / "head.safetensors")))
    model.head.to(next(p for p in peft_model.parameters()).device)
    model.eval()
    return QwenClassifier(model, QwenInputs(tok, base.config.vision_config, int(cfg["image_px"])), cfg)


def train(ds: Any, out: str | Path, *, model_path: str, weights: LossWeights, epochs: int = 3, lr: float = 2e-4,
          batch_pairs: int = 4, max_steps: int | None = None, seed: int = 0, progress: bool = True,
          data_path: str | Path | None = None, quantize: str = "auto", lora: LoraSettings | None = None,
          image_px: int = 112, val_max: int = 2000) -> dict[str, Any]:
    """LoRA fine-tuning with the procedural loss; ``epochs`` passes over the training pairs."""
    from vlpr_bridge.classifier.training import TrainConfig, pair_starts, split_episodes, train_loop

    lora = lora or LoraSettings()
    model, inputs = build(model_path, quantize=quantize, lora=lora, seed=seed, image_px=image_px)
    tr, _ = split_episodes(ds, 0.1, seed)
    steps = max(1, int(np.ceil(epochs * pair_starts(ds, tr).size / batch_pairs)))
    if max_steps is not None:
        steps = min(steps, int(max_steps))
    cfg = TrainConfig(steps=steps, batch_pairs=batch_pairs, lr=lr, weight_decay=0.0, seed=seed, val_max=val_max)
    clf = QwenClassifier(model, inputs)

    def forward(idx: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        return model(inputs(ds.inputs(idx)))

    summary = train_loop(model, forward, clf, ds, Path(out), cfg, weights, params=trainable(model), progress=progress,
                         eval_every=max(steps, 1))
    save(model, inputs, out, model_path=model_path, lora=lora, training={"data": str(data_path) if data_path else None,
         "episode_seeds": sorted(int(s) for s in np.unique(ds["episode_seed"])), "epochs": epochs,
         **{k: summary[k] for k in ("train_config", "loss_weights", "train_samples", "val_samples", "wall_s")}},
         validation=summary["val"])
    return summary
