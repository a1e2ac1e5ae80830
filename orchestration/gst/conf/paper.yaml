# §3.4.4's hyperparameters, for real VisDial v1.0 and precomputed region features on GPUs.
# (The paper's encoder is ViLBERT with 36 Faster R-CNN boxes and a 12-layer, 12-head, 768-wide decoder,
# Adam at 1e-5 warmed to 2e-5, batch 72 for 70 epochs; here the same shape on ela's dialog model.)
dialog: {d_model: 768, n_heads: 12, enc_layers: 12, dec_layers: 12, epochs: 70, batch_size: 72, lr: 2.0e-5,
         max_target: 25, threads: 8}
sampling: {top_k: 7, temperature: 0.7, block_ngram: 4, max_len: 25}
iterations: 3
tau: 50.0
rounds: 10
actors: 8
clip: {name: ViT-B-16, pretrained: openai}
