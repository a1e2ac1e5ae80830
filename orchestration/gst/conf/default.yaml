# The README's main job on the embedded default: the low-data regime of §3.5.3 (30% of the gold
# dialogs, silver of size 5N), three iterations, the tiny sim-pretrained CLIP. 31.8 min measured on 2
# cores with the CLIP cached (run ddc14ddd; docs/gst.md, "What the default gave here").
# 200 val dialogs with dense relevance on all 10 rounds: 2,000 paired rounds per model for the findings;
# test keeps 20 (it is not in the findings). Each split is scored over both actors, so evaluation costs
# (2,000 + 200) / 2 round-scorings per model instead of max(600, 600): about +40 s per model, +3 min.
data: {train: 400, val: 200, test: 20, pool: 700, ood: 320, shard_size: 40}
clip: {pretrained: ela-sim}  # the tiny CLIP pretrained on the sim's pairs (built once, cached)
# at most 20 epochs, stopped 2 epochs after the loss on 10% of the gold dialogs held out last fell
# copy: the decoders may copy words of their context (the caption names each object's colour); the
# teacher beats the answer prior by 5.8 NDCG points [+4.3, +7.3] with it (run ddc14ddd's findings), by
# 0.5 [-0.5, +1.5] without it (run f61cb81e's offline check) (docs/gst.md, "A decoder that copies ...")
dialog: {d_model: 128, n_heads: 4, enc_layers: 2, dec_layers: 2, epochs: 20, patience: 2, holdout: 0.1,
         batch_size: 64, threads: 2, length_buckets: 50,  # batches of similar history length: 1.5x faster steps
         copy: true}
# at most, from the teacher's weights (student_warm_start); silver accumulates. Chosen on val (run 179a1a6f's
# iteration-1 data, student - teacher NDCG): 2 epochs +0.3 [-0.3, +0.9], 4 +1.1 [+0.5, +1.7], 6 +1.1 [+0.4, +1.8]
student_epochs: 4
tau_keep: 0.32  # τ fitted on iteration 1 to keep 32% of the silver answers, the share §3.4.2 kept
iterations: 3
gold_fraction: 0.3
silver_per_gold: 5.0
rounds: 10
shard_size: 30
# §3.6 on one dense round of each of the first 80 val dialogs, the token attack over 2 seeds: 80 x 34
# scorings per model, the cost of the former 60 rounds x 46 (5 seeds)
robustness_dialogs: 80
attack_seeds: 2
