# `promtool test rules isnet.rules.test.yml`: each alert fires on the
# series that should raise it, and only there.
rule_files:
  - isnet.rules.yml
evaluation_interval: 1m
tests:
  - interval: 1m
    input_series:
      - series: 'isnet_global_test_passed{network="bad"}'
        values: '0x40'
      - series: 'isnet_global_test_passed{network="good"}'
        values: '1x40'
      - series: 'isnet_last_innovation_p_value{network="bad"}'
        values: '0.5 0.5 0.5 0.5 0.002x36'
      - series: 'isnet_last_innovation_p_value{network="good"}'
        values: '0.3x40'
      - series: 'isnet_sigma0_squared{network="bad"}'
        values: '3x40'
      - series: 'isnet_sigma0_squared{network="good"}'
        values: '1.02x40'
      # Ten traverse posts a minute, nine of them slower than 5 s.
      - series: 'isnet_http_request_duration_seconds_bucket{method="POST",route="/v1/networks/{network}/traverses",status="201",le="5"}'
        values: '0+1x40'
      - series: 'isnet_http_request_duration_seconds_bucket{method="POST",route="/v1/networks/{network}/traverses",status="201",le="10"}'
        values: '0+10x40'
      - series: 'isnet_http_request_duration_seconds_bucket{method="POST",route="/v1/networks/{network}/traverses",status="201",le="+Inf"}'
        values: '0+10x40'
    alert_rule_test:
      - eval_time: 5m
        alertname: IsnetGlobalTestFailed
        exp_alerts: []
      - eval_time: 15m
        alertname: IsnetGlobalTestFailed
        exp_alerts:
          - exp_labels:
              severity: warning
              network: bad
            exp_annotations:
              summary: "isnet network bad fails the global test of v'Pv"
              description: 'Look at isnet_max_abs_w and the flagged residuals of the latest traverses; a blunder or a wrong control point is the usual cause.'
      - eval_time: 3m
        alertname: IsnetInnovationTestFailed
        exp_alerts: []
      - eval_time: 5m
        alertname: IsnetInnovationTestFailed
        exp_alerts:
          - exp_labels:
              severity: warning
              network: bad
            exp_annotations:
              summary: 'the latest traverse of isnet network bad fails its innovation test'
              description: 'Check that traverse before more are posted on top of it; delete and re-post it once corrected.'
      - eval_time: 20m
        alertname: IsnetSigma0SquaredOutOfBand
        exp_alerts: []
      - eval_time: 35m
        alertname: IsnetSigma0SquaredOutOfBand
        exp_alerts:
          - exp_labels:
              severity: warning
              network: bad
            exp_annotations:
              summary: 'sigma0^2 of isnet network bad is outside 0.5 to 2'
              description: 'The stochastic model does not fit the survey; revisit the network model before trusting its sigmas.'
      - eval_time: 5m
        alertname: IsnetIngestLatencyHigh
        exp_alerts: []
      - eval_time: 20m
        alertname: IsnetIngestLatencyHigh
        exp_alerts:
          - exp_labels:
              severity: warning
            exp_annotations:
              summary: 'isnet takes more than 5 s to ingest a traverse (95th percentile)'
              description: 'Look at the size of the networks (isnet_stations) and at the machine; docs/performance.md gives the expected times.'
