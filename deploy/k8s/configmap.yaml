# The experiment the master runs, mounted at /etc/kinevo/experiment.toml. To run another:
#   kubectl create configmap kinevo-experiment --from-file=experiment.toml=experiments/NAME.toml \
#     --dry-run=client -o yaml | kubectl apply -f -
apiVersion: v1
kind: ConfigMap
metadata:
  name: kinevo-experiment
  labels:
    app.kubernetes.io/name: kinevo
data:
  experiment.toml: |
    # Thesis §4.6.2: grasping by evolution alone. Every weight of a 14-unit genetic group evolves from
    # random genes with bit-flip mutation, scored by eq. 4.2. The baseline the combined experiments beat.
    # 2,000 generations as the thesis ran them (its third threshold fell after 1,800). Expected wall
    # time on 2 cores: about 1 h if every generation stays at 4 trials, 3.7 h at 16 (≈ 1.65 s per
    # generation per 4 trials per individual; teaching none).
    name = "grasp-pure"
    description = "Grasping, pure evolution (14 genetic hidden units, bitflip), fitness eq. 4.2"
    seed = 1
    
    [task]
    kind = "grasp"            # 320 steps; the table is off for the last 20
    
    [network]
    genetic_hidden = 14
    
    [evolution]
    mode = "pure"
    mutation = "bitflip"      # p = max(0.025, 0.5 * 0.99^g)
    parents = 20
    generations = 2000
    
    [fitness]
    # Thesis eq. 4.2
    formula = "0.1*dist + 0.2*touch + 0.1*open_far*close_near + 0.5*grasp + 0.2*grasp_succ"
