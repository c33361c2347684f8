openapi: 3.0.3
info:
  title: isnet
  version: 0.1.0
  description: |
    Rigorous, self-calibrating sequential network adjustment of inertial
    surveys (Hannah & Mueller 1981). This document describes the wire contract
    of shared/API.md exactly, plus `GET .../control/{station}`. It is served
    at `GET /openapi.yaml`.
    Units are in every field name that has one. Coordinates are decimal
    degrees (east longitude positive). Parameter names are
    `station/<id>/lat|lon` and `traverse/<id>/<scale_lat|scale_lon|misalignment_n|misalignment_e|schuler_amplitude>`;
    model units are arcseconds for coordinates and the Schuler amplitude,
    dimensionless for scale factors and misalignments.
    Every solution-dependent answer carries `ETag: "<network>-<revision>"`;
    a request whose `If-None-Match` matches gets 304 with no body.
servers:
  - url: http://127.0.0.1:8080
paths:
  /:
    get:
      summary: The dashboard (`?network=NAME` picks a network)
      parameters:
        - name: network
          in: query
          required: false
          schema: {type: string}
      responses:
        '200':
          description: The dashboard page
          content:
            text/html:
              schema: {type: string}
  /dashboard.js:
    get:
      summary: The dashboard's script
      responses:
        '200':
          description: JavaScript
          content:
            text/javascript:
              schema: {type: string}
  /dashboard.css:
    get:
      summary: The dashboard's style sheet
      responses:
        '200':
          description: CSS
          content:
            text/css:
              schema: {type: string}
  /v1/networks:
    get:
      summary: List the networks
      responses:
        '200':
          description: Every network on the server
          content:
            application/json:
              schema:
                type: array
                items: {$ref: '#/components/schemas/NetworkSummary'}
  /v1/networks/{network}:
    parameters:
      - $ref: '#/components/parameters/network'
    put:
      summary: Create a network, or confirm an existing one
      requestBody:
        required: false
        content:
          application/json:
            schema: {$ref: '#/components/schemas/NetworkBody'}
      responses:
        '201': {$ref: '#/components/responses/Network'}
        '200': {$ref: '#/components/responses/Network'}
        '400': {$ref: '#/components/responses/Error'}
        '409': {$ref: '#/components/responses/Error'}
        '413': {$ref: '#/components/responses/Error'}
        '422': {$ref: '#/components/responses/Error'}
        '503': {$ref: '#/components/responses/Error'}
    get:
      summary: The model and quality summary of a network
      parameters:
        - $ref: '#/components/parameters/ifNoneMatch'
      responses:
        '200': {$ref: '#/components/responses/Network'}
        '304': {$ref: '#/components/responses/NotModified'}
        '404': {$ref: '#/components/responses/Error'}
  /v1/networks/{network}/control:
    parameters:
      - $ref: '#/components/parameters/network'
    get:
      summary: List the control records
      parameters:
        - $ref: '#/components/parameters/ifNoneMatch'
      responses:
        '200':
          description: Control records by station
          headers: {ETag: {$ref: '#/components/headers/ETag'}}
          content:
            application/json:
              schema:
                type: array
                items: {$ref: '#/components/schemas/ControlPoint'}
        '304': {$ref: '#/components/responses/NotModified'}
        '404': {$ref: '#/components/responses/Error'}
  /v1/networks/{network}/control/{station}:
    parameters:
      - $ref: '#/components/parameters/network'
      - $ref: '#/components/parameters/station'
    put:
      summary: Put a control record (constraint or check)
      description: |
        A constraint enters the solution at once; changing or removing an
        existing constraint rebuilds the solution from the stored observations.
      requestBody:
        required: true
        content:
          application/json:
            schema: {$ref: '#/components/schemas/ControlInput'}
      responses:
        '201': {$ref: '#/components/responses/ControlWritten'}
        '200': {$ref: '#/components/responses/ControlWritten'}
        '400': {$ref: '#/components/responses/Error'}
        '404': {$ref: '#/components/responses/Error'}
        '413': {$ref: '#/components/responses/Error'}
        '422': {$ref: '#/components/responses/Error'}
        '503': {$ref: '#/components/responses/Error'}
    get:
      summary: One control record
      parameters:
        - $ref: '#/components/parameters/ifNoneMatch'
      responses:
        '200':
          description: The record
          headers: {ETag: {$ref: '#/components/headers/ETag'}}
          content:
            application/json:
              schema: {$ref: '#/components/schemas/ControlPoint'}
        '304': {$ref: '#/components/responses/NotModified'}
        '404': {$ref: '#/components/responses/Error'}
    delete:
      summary: Remove a control record
      responses:
        '200': {$ref: '#/components/responses/ControlWritten'}
        '404': {$ref: '#/components/responses/Error'}
        '422': {$ref: '#/components/responses/Error'}
        '503': {$ref: '#/components/responses/Error'}
  /v1/networks/{network}/traverses:
    parameters:
      - $ref: '#/components/parameters/network'
    post:
      summary: Add a traverse (sequential update)
      description: |
        201 with the innovation test of the traverse on arrival. Posting the
        same id with an identical body again is 200 with the stored answer;
        with a different body it is 409. The same traverse may come as CSV
        (`Content-Type: text/csv`): a header line `station,time,lat,lon`
        (any order and case, extra columns ignored, a UTF-8 byte order mark
        and CRLF line ends accepted, blank rows skipped), one point a line,
        and `id`, `direction`, `origin` in the query. The answers are those
        of the JSON body, and re-posts compare the parsed traverse, so the
        same traverse sent as CSV and then as JSON is the 200 re-post. A CSV
        that does not read is 400 `invalid_csv` with `details.line` and
        `details.column` (from 1); a validation error of a point carries its
        CSV line in the message and in `details.line`.
      parameters:
        - name: id
          in: query
          required: false
          description: CSV only (required there); the traverse id
          schema: {type: string}
        - name: direction
          in: query
          required: false
          description: CSV only; derived from the end points when absent
          schema: {type: string, enum: [NS, EW]}
        - name: origin
          in: query
          required: false
          description: CSV only; derived from the control records when absent
          schema: {type: string, enum: [control, smoothed]}
      requestBody:
        required: true
        content:
          application/json:
            schema: {$ref: '#/components/schemas/TraverseInput'}
          text/csv:
            schema: {type: string}
            example: |
              station,time,lat,lon
              25411,1980-06-10T14:03:00Z,49.0012345678,-98.0012345678
              25412,1980-06-10T14:17:30Z,49.0812345678,-98.0012345678
      responses:
        '201': {$ref: '#/components/responses/TraverseAccepted'}
        '200': {$ref: '#/components/responses/TraverseAccepted'}
        '400': {$ref: '#/components/responses/Error'}
        '404': {$ref: '#/components/responses/Error'}
        '409': {$ref: '#/components/responses/Error'}
        '413': {$ref: '#/components/responses/Error'}
        '422': {$ref: '#/components/responses/Error'}
        '503': {$ref: '#/components/responses/Error'}
    get:
      summary: List the traverses in order of arrival
      parameters:
        - $ref: '#/components/parameters/ifNoneMatch'
      responses:
        '200':
          description: Traverse summaries
          headers: {ETag: {$ref: '#/components/headers/ETag'}}
          content:
            application/json:
              schema:
                type: array
                items: {$ref: '#/components/schemas/TraverseSummary'}
        '304': {$ref: '#/components/responses/NotModified'}
        '404': {$ref: '#/components/responses/Error'}
  /v1/networks/{network}/traverses/{id}:
    parameters:
      - $ref: '#/components/parameters/network'
      - name: id
        in: path
        required: true
        schema: {type: string}
    get:
      summary: A traverse with its system parameters and residuals
      parameters:
        - $ref: '#/components/parameters/ifNoneMatch'
      responses:
        '200':
          description: The traverse
          headers: {ETag: {$ref: '#/components/headers/ETag'}}
          content:
            application/json:
              schema: {$ref: '#/components/schemas/TraverseView'}
        '304': {$ref: '#/components/responses/NotModified'}
        '404': {$ref: '#/components/responses/Error'}
    delete:
      summary: Remove a traverse; the result equals a network that never had it
      responses:
        '200': {$ref: '#/components/responses/Revision'}
        '404': {$ref: '#/components/responses/Error'}
        '422': {$ref: '#/components/responses/Error'}
        '503': {$ref: '#/components/responses/Error'}
  /v1/networks/{network}/stations:
    parameters:
      - $ref: '#/components/parameters/network'
    get:
      summary: Every adjusted station
      parameters:
        - $ref: '#/components/parameters/ifNoneMatch'
      responses:
        '200':
          description: Stations in order of entry
          headers: {ETag: {$ref: '#/components/headers/ETag'}}
          content:
            application/json:
              schema:
                type: array
                items: {$ref: '#/components/schemas/Station'}
        '304': {$ref: '#/components/responses/NotModified'}
        '404': {$ref: '#/components/responses/Error'}
  /v1/networks/{network}/stations/{station}:
    parameters:
      - $ref: '#/components/parameters/network'
      - $ref: '#/components/parameters/station'
    get:
      summary: One adjusted station
      parameters:
        - $ref: '#/components/parameters/ifNoneMatch'
      responses:
        '200':
          description: The station
          headers: {ETag: {$ref: '#/components/headers/ETag'}}
          content:
            application/json:
              schema: {$ref: '#/components/schemas/Station'}
        '304': {$ref: '#/components/responses/NotModified'}
        '404': {$ref: '#/components/responses/Error'}
  /v1/networks/{network}/reliability:
    parameters:
      - $ref: '#/components/parameters/network'
    get:
      summary: How well each station's observations are checked
      description: >
        One entry per station, in the order of `GET .../stations`: the
        largest |w| and the largest minimal detectable bias over its
        observations in every traverse through it (the `w_lat`, `w_lon`,
        `mdb_lat_m` and `mdb_lon_m` of `GET .../traverses/{id}`), null when
        none of them is controlled. The dashboard colours its map by them.
      parameters:
        - $ref: '#/components/parameters/ifNoneMatch'
      responses:
        '200':
          description: Stations in order of entry
          headers: {ETag: {$ref: '#/components/headers/ETag'}}
          content:
            application/json:
              schema:
                type: array
                items: {$ref: '#/components/schemas/StationReliability'}
        '304': {$ref: '#/components/responses/NotModified'}
        '404': {$ref: '#/components/responses/Error'}
  /v1/networks/{network}/covariance:
    parameters:
      - $ref: '#/components/parameters/network'
    get:
      summary: A block of the covariance matrix, in model units
      parameters:
        - name: params
          in: query
          required: true
          description: Comma-separated parameter names
          schema: {type: string}
          example: station/25411/lat,station/25411/lon,traverse/R03-D/scale_lat
        - $ref: '#/components/parameters/ifNoneMatch'
      responses:
        '200':
          description: The block
          headers: {ETag: {$ref: '#/components/headers/ETag'}}
          content:
            application/json:
              schema: {$ref: '#/components/schemas/CovarianceBlock'}
        '304': {$ref: '#/components/responses/NotModified'}
        '400': {$ref: '#/components/responses/Error'}
        '404': {$ref: '#/components/responses/Error'}
  /v1/networks/{network}/quality:
    parameters:
      - $ref: '#/components/parameters/network'
    get:
      summary: The quality summary dashboards poll
      parameters:
        - $ref: '#/components/parameters/ifNoneMatch'
      responses:
        '200':
          description: Quality
          headers: {ETag: {$ref: '#/components/headers/ETag'}}
          content:
            application/json:
              schema: {$ref: '#/components/schemas/Quality'}
        '304': {$ref: '#/components/responses/NotModified'}
        '404': {$ref: '#/components/responses/Error'}
  /v1/networks/{network}/checkpoints:
    parameters:
      - $ref: '#/components/parameters/network'
    get:
      summary: Published minus adjusted at the check points
      parameters:
        - $ref: '#/components/parameters/ifNoneMatch'
      responses:
        '200':
          description: The check-point table
          headers: {ETag: {$ref: '#/components/headers/ETag'}}
          content:
            application/json:
              schema: {$ref: '#/components/schemas/CheckPoints'}
        '304': {$ref: '#/components/responses/NotModified'}
        '404': {$ref: '#/components/responses/Error'}
  /v1/networks/{network}/history:
    parameters:
      - $ref: '#/components/parameters/network'
    get:
      summary: One entry per revision, oldest first
      parameters:
        - $ref: '#/components/parameters/ifNoneMatch'
      responses:
        '200':
          description: History
          headers: {ETag: {$ref: '#/components/headers/ETag'}}
          content:
            application/json:
              schema:
                type: array
                items: {$ref: '#/components/schemas/HistoryEntry'}
        '304': {$ref: '#/components/responses/NotModified'}
        '404': {$ref: '#/components/responses/Error'}
  /v1/networks/{network}/solve:
    parameters:
      - $ref: '#/components/parameters/network'
    post:
      summary: Re-linearize with the batch Gauss-Newton adjustment
      responses:
        '200':
          description: The re-solved quality and the largest coordinate change
          content:
            application/json:
              schema: {$ref: '#/components/schemas/SolveResult'}
        '404': {$ref: '#/components/responses/Error'}
        '422': {$ref: '#/components/responses/Error'}
        '503': {$ref: '#/components/responses/Error'}
  /v1/networks/{network}/plan:
    parameters:
      - $ref: '#/components/parameters/network'
    post:
      summary: Predict what planned traverses would do (DESIGN.md section 9); changes nothing
      description: >-
        Planned traverses have the shape of traverses; their points' lat and
        lon are approximate and used only for stations not yet in the
        network. The answer gives every station's predicted sigmas and
        ellipse beside the current ones, the largest station sigma before and
        after, and each planned observation's redundancy and minimal
        detectable bias. The network's revision, journal and ETag stay.
      requestBody:
        required: true
        content:
          application/json:
            schema: {$ref: '#/components/schemas/PlanInput'}
      responses:
        '200':
          description: The prediction
          headers: {ETag: {$ref: '#/components/headers/ETag'}}
          content:
            application/json:
              schema: {$ref: '#/components/schemas/Plan'}
        '400': {$ref: '#/components/responses/Error'}
        '404': {$ref: '#/components/responses/Error'}
        '409': {$ref: '#/components/responses/Error'}
        '413': {$ref: '#/components/responses/Error'}
        '422': {$ref: '#/components/responses/Error'}
  /v1/networks/{network}/export:
    parameters:
      - $ref: '#/components/parameters/network'
    get:
      summary: The solution for GIS (GeoJSON) or spreadsheets (CSV)
      description: |
        `format=geojson` answers an RFC 7946 FeatureCollection, longitude
        first: a Point per station (the station object's fields as
        properties), a LineString per traverse through its adjusted stations
        (direction, origin, innovation and the system parameters with their
        sigmas), a LineString per check point from its adjusted to its
        published position, and with `ellipses` a closed Polygon per station
        tracing its error ellipse (64 vertices). Every feature's `kind`
        property says which it is. `format=csv` answers one line per station
        after the header
        `station,lat,lon,sigma_north_m,sigma_east_m,semi_major_m,semi_minor_m,azimuth_deg,role`
        (role empty without control). Numbers are written so that they read
        back to the same doubles.
      parameters:
        - name: format
          in: query
          required: true
          schema: {type: string, enum: [geojson, csv]}
        - name: ellipses
          in: query
          required: false
          description: GeoJSON only; the standard (1-sigma) or the 95 % ellipse
          schema: {type: string, enum: [standard, '95']}
        - $ref: '#/components/parameters/ifNoneMatch'
      responses:
        '200':
          description: The export
          headers: {ETag: {$ref: '#/components/headers/ETag'}}
          content:
            application/geo+json:
              schema: {$ref: '#/components/schemas/FeatureCollection'}
            text/csv:
              schema: {type: string}
        '304': {$ref: '#/components/responses/NotModified'}
        '400': {$ref: '#/components/responses/Error'}
        '404': {$ref: '#/components/responses/Error'}
  /openapi.yaml:
    get:
      summary: This document, byte for byte
      responses:
        '200':
          description: The contract
          content:
            application/yaml:
              schema: {type: object, description: 'this OpenAPI document'}
  /metrics:
    get:
      summary: Prometheus text exposition (docs/monitoring.md)
      description: |
        Per network (label `network`) the quality summary as gauges:
        `isnet_revision`, `isnet_traverses`, `isnet_stations`, `isnet_dof`,
        `isnet_vtpv`, `isnet_sigma0_squared` (absent without redundancy),
        `isnet_global_test_passed` (1 or 0), `isnet_max_abs_w` (absent when
        nothing is controlled), `isnet_max_station_sigma_meters`,
        `isnet_last_innovation_p_value` (the latest traverse still in the
        network). For the service, `isnet_http_requests_total` and the
        histogram `isnet_http_request_duration_seconds`, both by `method`,
        `route` (the route template of this document, `unmatched` for no
        route) and `status`. Open like every read unless `--protect-reads`.
      responses:
        '200':
          description: The exposition
          content:
            text/plain:
              schema: {type: string}
        '401': {$ref: '#/components/responses/Error'}
components:
  parameters:
    network:
      name: network
      in: path
      required: true
      schema: {type: string, minLength: 1, maxLength: 64, pattern: '^[A-Za-z0-9._:-]+$'}
    station:
      name: station
      in: path
      required: true
      schema: {type: string}
    ifNoneMatch:
      name: If-None-Match
      in: header
      required: false
      schema: {type: string}
  headers:
    ETag:
      description: '"<network>-<revision>"'
      schema: {type: string}
  responses:
    Error:
      description: An error; bad input changes nothing
      content:
        application/json:
          schema: {$ref: '#/components/schemas/Error'}
    NotModified:
      description: The network is still at the revision of If-None-Match
      headers: {ETag: {$ref: '#/components/headers/ETag'}}
    Network:
      description: A network with its model and quality
      headers: {ETag: {$ref: '#/components/headers/ETag'}}
      content:
        application/json:
          schema: {$ref: '#/components/schemas/NetworkView'}
    ControlWritten:
      description: The record as stored and the revision
      content:
        application/json:
          schema: {$ref: '#/components/schemas/ControlWritten'}
    TraverseAccepted:
      description: The traverse's arrival
      content:
        application/json:
          schema: {$ref: '#/components/schemas/TraverseAccepted'}
    Revision:
      description: The revision after the change
      content:
        application/json:
          schema: {$ref: '#/components/schemas/Revision'}
  schemas:
    Error:
      type: object
      required: [error]
      properties:
        error:
          type: object
          required: [code, message, details]
          properties:
            code: {type: string, description: snake_case code}
            message: {type: string}
            details: {type: object, additionalProperties: true}
    ModelConfig:
      type: object
      additionalProperties: false
      properties:
        origin_sigma_arcsec:
          type: object
          additionalProperties: false
          properties:
            control: {type: number, exclusiveMinimum: true, minimum: 0, default: 0.01}
            smoothed: {type: number, exclusiveMinimum: true, minimum: 0, default: 0.02}
        drift_arcsec_per_hour:
          type: object
          additionalProperties: false
          properties:
            along: {type: number, minimum: 0, default: 0.15}
            across: {type: number, minimum: 0, default: 0.30}
        prior_sigma:
          type: object
          additionalProperties: false
          properties:
            scale: {type: number, exclusiveMinimum: true, minimum: 0, default: 0.00015}
            misalignment: {type: number, exclusiveMinimum: true, minimum: 0, default: 0.00015}
            schuler_amplitude_arcsec: {type: number, exclusiveMinimum: true, minimum: 0, default: 0.30940}
        schuler_period_minutes: {type: number, exclusiveMinimum: true, minimum: 0, default: 84.4}
        control_sigma_arcsec: {type: number, exclusiveMinimum: true, minimum: 0, default: 0.01}
        correlation:
          description: >-
            Correlation in time of each traverse's observations (DESIGN.md
            section 8). `tau_minutes` null or the whole object absent: the
            paper's diagonal weights; answers leave the object out then.
          type: object
          additionalProperties: false
          properties:
            tau_minutes: {type: number, nullable: true, exclusiveMinimum: true, minimum: 0, maximum: 10000}
    NetworkBody:
      type: object
      additionalProperties: false
      properties:
        model: {$ref: '#/components/schemas/ModelConfig'}
    NetworkView:
      type: object
      required: [network, model, quality]
      properties:
        network: {type: string}
        model: {$ref: '#/components/schemas/ModelConfig'}
        quality: {$ref: '#/components/schemas/Quality'}
    NetworkSummary:
      type: object
      required: [network, revision, traverses, stations, updated_at]
      properties:
        network: {type: string}
        revision: {type: integer}
        traverses: {type: integer}
        stations: {type: integer}
        updated_at: {type: string, format: date-time}
    ControlRole:
      type: string
      enum: [constraint, check]
    ControlInput:
      type: object
      additionalProperties: false
      required: [lat, lon, role]
      properties:
        lat: {type: number, minimum: -90, maximum: 90}
        lon: {type: number, minimum: -180, maximum: 180}
        sigma_arcsec: {type: number, minimum: 0.000001, maximum: 10000}
        sigma_lat_arcsec: {type: number, minimum: 0.000001, maximum: 10000}
        sigma_lon_arcsec: {type: number, minimum: 0.000001, maximum: 10000}
        role: {$ref: '#/components/schemas/ControlRole'}
    ControlPoint:
      type: object
      required: [station, lat, lon, sigma_lat_arcsec, sigma_lon_arcsec, role]
      properties:
        station: {type: string}
        lat: {type: number}
        lon: {type: number}
        sigma_lat_arcsec: {type: number}
        sigma_lon_arcsec: {type: number}
        role: {$ref: '#/components/schemas/ControlRole'}
    ControlWritten:
      type: object
      required: [network, revision]
      properties:
        network: {type: string}
        revision: {type: integer}
        control: {$ref: '#/components/schemas/ControlPoint'}
    Revision:
      type: object
      required: [network, revision]
      properties:
        network: {type: string}
        revision: {type: integer}
    PointInput:
      type: object
      additionalProperties: false
      required: [station, time, lat, lon]
      properties:
        station: {type: string, minLength: 1, maxLength: 64, pattern: '^[A-Za-z0-9._:-]+$'}
        time: {type: string, format: date-time}
        lat: {type: number, minimum: -90, maximum: 90}
        lon: {type: number, minimum: -180, maximum: 180}
    PlanInput:
      type: object
      additionalProperties: false
      required: [traverses]
      properties:
        traverses:
          type: array
          items: {$ref: '#/components/schemas/TraverseInput'}
    Plan:
      type: object
      required: [network, revision, planned, stations, largest_sigma_m, observations]
      properties:
        network: {type: string}
        revision: {type: integer, description: The revision the prediction starts from}
        planned: {type: array, items: {type: string}}
        stations:
          type: array
          items:
            type: object
            required: [station, sigma_north_m, sigma_east_m, ellipse, before]
            properties:
              station: {type: string}
              sigma_north_m: {type: number}
              sigma_east_m: {type: number}
              ellipse: {$ref: '#/components/schemas/Ellipse'}
              before:
                type: object
                nullable: true
                description: The sigmas now; null for a station only the plan reaches
                required: [sigma_north_m, sigma_east_m]
                properties:
                  sigma_north_m: {type: number}
                  sigma_east_m: {type: number}
        largest_sigma_m:
          type: object
          required: [before, after]
          properties:
            before: {type: number}
            after: {type: number}
        observations:
          type: array
          items:
            type: object
            required: [traverse, point, station, component, redundancy, mdb_m]
            properties:
              traverse: {type: string}
              point: {type: integer, description: Index in the planned traverse's points}
              station: {type: string}
              component: {type: string, enum: [lat, lon]}
              redundancy: {type: number, nullable: true}
              mdb_m: {type: number, nullable: true}
    TraverseInput:
      type: object
      additionalProperties: false
      required: [id, points]
      properties:
        id: {type: string, minLength: 1, maxLength: 64, pattern: '^[A-Za-z0-9._:-]+$'}
        direction: {type: string, enum: [NS, EW]}
        origin: {type: string, enum: [control, smoothed]}
        points:
          type: array
          minItems: 2
          items: {$ref: '#/components/schemas/PointInput'}
    Innovation:
      type: object
      required: [vtpv, dof, p_value, passed]
      properties:
        vtpv: {type: number}
        dof: {type: integer}
        p_value: {type: number}
        passed: {type: boolean}
    TraverseAccepted:
      type: object
      required: [network, revision, traverse, new_stations, observations, innovation, quality]
      properties:
        network: {type: string}
        revision: {type: integer}
        traverse: {type: string}
        new_stations: {type: array, items: {type: string}}
        observations: {type: integer}
        innovation: {$ref: '#/components/schemas/Innovation'}
        quality: {$ref: '#/components/schemas/Quality'}
        linearization: {$ref: '#/components/schemas/Linearization'}
    Linearization:
      description: >-
        How the traverse was linearized (DESIGN.md 5a): its own
        re-linearization at its local solution before the update, and the
        network's relinearization after it, which keeps the sequential
        solution on the converged batch one. Absent from answers stored by
        versions before it existed.
      type: object
      required: [traverse, network]
      properties:
        traverse:
          type: object
          required: [iterations, converged]
          properties:
            iterations: {type: integer, description: Linearization points tried}
            converged: {type: boolean, description: False when it stopped at its iteration limit}
        network:
          type: object
          required: [steps, converged, first_step_m, last_step_m]
          properties:
            steps: {type: integer, description: Gauss-Newton steps after the update}
            converged: {type: boolean, description: 'False when it stopped short of the batch solution (at its step limit, or when a step grew); a batch re-solve then replaced it, so the solution answered is the batch one. When the re-solve does not converge either, the change is refused (422, code not_converged).'}
            first_step_m: {type: number, description: 'Largest change of a station or adjusted observation made by the first step, metres'}
            last_step_m: {type: number, description: The same for the last step}
    TraverseSummary:
      type: object
      required: [id, direction, origin, added_revision, points, stations, observations, new_stations, innovation]
      properties:
        id: {type: string}
        direction: {type: string, enum: [NS, EW]}
        origin: {type: string, enum: [control, smoothed]}
        added_revision: {type: integer}
        points: {type: integer}
        stations: {type: array, items: {type: string}, description: the stations of its points in order}
        observations: {type: integer}
        new_stations: {type: array, items: {type: string}}
        innovation: {$ref: '#/components/schemas/Innovation'}
    Estimate:
      type: object
      required: [value, sigma]
      properties:
        value: {type: number}
        sigma: {type: number}
    AngleEstimate:
      type: object
      required: [value_arcsec, sigma_arcsec]
      properties:
        value_arcsec: {type: number}
        sigma_arcsec: {type: number}
    SystemParameters:
      type: object
      required: [scale_lat, scale_lon, misalignment_n, misalignment_e, schuler_amplitude]
      properties:
        scale_lat: {$ref: '#/components/schemas/Estimate'}
        scale_lon: {$ref: '#/components/schemas/Estimate'}
        misalignment_n: {$ref: '#/components/schemas/Estimate'}
        misalignment_e: {$ref: '#/components/schemas/Estimate'}
        schuler_amplitude: {$ref: '#/components/schemas/AngleEstimate'}
    StationReliability:
      type: object
      required: [station, max_abs_w, max_mdb_m, observations, uncontrolled]
      properties:
        station: {type: string}
        max_abs_w: {type: number, nullable: true, minimum: 0, description: 'Largest |w| of its observations; null when none is controlled'}
        max_mdb_m: {type: number, nullable: true, minimum: 0, description: 'Largest minimal detectable bias of its observations, metres (north for latitude, east for longitude); null when none is controlled'}
        observations: {type: integer, minimum: 0, description: 'Its observations, two per traverse point'}
        uncontrolled: {type: integer, minimum: 0, description: 'Of those, the ones whose w is null'}
    Residual:
      type: object
      description: Adjusted observation minus observed, with w-tests (null where uncontrolled)
      required: [station, time, v_lat_arcsec, v_lon_arcsec, v_north_m, v_east_m, w_lat, w_lon, r_lat, r_lon, mdb_lat_m, mdb_lon_m, flagged_lat, flagged_lon]
      properties:
        station: {type: string}
        time: {type: string}
        v_lat_arcsec: {type: number}
        v_lon_arcsec: {type: number}
        v_north_m: {type: number}
        v_east_m: {type: number}
        w_lat: {type: number, nullable: true}
        w_lon: {type: number, nullable: true}
        r_lat: {type: number, nullable: true, description: 'Redundancy number q_vv / sigma^2 (DESIGN.md section 6)'}
        r_lon: {type: number, nullable: true}
        mdb_lat_m: {type: number, nullable: true, description: 'Minimal detectable bias, metres north (DESIGN.md section 9)'}
        mdb_lon_m: {type: number, nullable: true, description: Minimal detectable bias, metres east}
        flagged_lat: {type: boolean}
        flagged_lon: {type: boolean}
    TraverseView:
      type: object
      required: [id, direction, origin, revision, added_revision, innovation, parameters, residuals]
      properties:
        id: {type: string}
        direction: {type: string, enum: [NS, EW]}
        origin: {type: string, enum: [control, smoothed]}
        revision: {type: integer, description: revision of the solution shown}
        added_revision: {type: integer}
        innovation: {$ref: '#/components/schemas/Innovation'}
        parameters: {$ref: '#/components/schemas/SystemParameters'}
        residuals:
          type: array
          items: {$ref: '#/components/schemas/Residual'}
    FeatureCollection:
      type: object
      description: RFC 7946; see `GET .../export`
      required: [type, features]
      properties:
        type: {type: string, enum: [FeatureCollection]}
        features:
          type: array
          items: {$ref: '#/components/schemas/Feature'}
    Feature:
      type: object
      required: [type, geometry, properties]
      properties:
        type: {type: string, enum: [Feature]}
        id: {type: string, description: '`<kind>/<station or traverse id>`'}
        geometry:
          type: object
          required: [type, coordinates]
          properties:
            type: {type: string, enum: [Point, LineString, Polygon]}
            coordinates: {type: array}
        properties:
          type: object
          required: [kind]
          additionalProperties: true
          properties:
            kind: {type: string, enum: [station, traverse, checkpoint, ellipse]}
    Ellipse:
      type: object
      required: [semi_major_m, semi_minor_m, azimuth_deg, confidence, semi_major_95_m, semi_minor_95_m]
      properties:
        semi_major_m: {type: number}
        semi_minor_m: {type: number}
        azimuth_deg: {type: number, minimum: 0, maximum: 180}
        confidence: {type: number}
        semi_major_95_m: {type: number}
        semi_minor_95_m: {type: number}
    Station:
      type: object
      required: [station, lat, lon, sigma_lat_arcsec, sigma_lon_arcsec, sigma_north_m, sigma_east_m, ellipse, control, traverses]
      properties:
        station: {type: string}
        lat: {type: number}
        lon: {type: number}
        sigma_lat_arcsec: {type: number}
        sigma_lon_arcsec: {type: number}
        sigma_north_m: {type: number}
        sigma_east_m: {type: number}
        ellipse: {$ref: '#/components/schemas/Ellipse'}
        control:
          type: object
          nullable: true
          required: [role, lat, lon]
          properties:
            role: {$ref: '#/components/schemas/ControlRole'}
            lat: {type: number}
            lon: {type: number}
        traverses: {type: array, items: {type: string}}
    CovarianceBlock:
      type: object
      required: [params, units, matrix]
      properties:
        params: {type: array, items: {type: string}}
        units: {type: array, items: {type: string}}
        matrix:
          type: array
          items: {type: array, items: {type: number}}
    GlobalTest:
      type: object
      required: [alpha, lower, upper, passed]
      properties:
        alpha: {type: number}
        lower: {type: number, nullable: true}
        upper: {type: number, nullable: true}
        passed: {type: boolean}
    MaxAbsW:
      type: object
      nullable: true
      required: [value, traverse, station, component]
      properties:
        value: {type: number}
        traverse: {type: string}
        station: {type: string}
        component: {type: string, enum: [lat, lon]}
    Quality:
      type: object
      required: [network, revision, traverses, stations, observations, prior_observations, parameters, dof, vtpv, sigma0_squared, global_test, max_abs_w, updated_at]
      properties:
        network: {type: string}
        revision: {type: integer}
        traverses: {type: integer}
        stations: {type: integer}
        observations: {type: integer}
        prior_observations: {type: integer}
        parameters: {type: integer}
        dof: {type: integer}
        vtpv: {type: number}
        sigma0_squared: {type: number, nullable: true}
        global_test: {$ref: '#/components/schemas/GlobalTest'}
        max_abs_w: {$ref: '#/components/schemas/MaxAbsW'}
        updated_at: {type: string, format: date-time}
    CheckPoint:
      type: object
      required: [station, d_north_m, d_east_m, sigma_north_m, sigma_east_m]
      properties:
        station: {type: string}
        d_north_m: {type: number}
        d_east_m: {type: number}
        sigma_north_m: {type: number}
        sigma_east_m: {type: number}
    CheckPoints:
      type: object
      required: [points, rms_north_m, rms_east_m, mean_north_m, mean_east_m, rms_after_mean_north_m, rms_after_mean_east_m, helmert]
      properties:
        points: {type: array, items: {$ref: '#/components/schemas/CheckPoint'}}
        rms_north_m: {type: number, nullable: true}
        rms_east_m: {type: number, nullable: true}
        mean_north_m: {type: number, nullable: true}
        mean_east_m: {type: number, nullable: true}
        rms_after_mean_north_m: {type: number, nullable: true}
        rms_after_mean_east_m: {type: number, nullable: true}
        helmert: {$ref: '#/components/schemas/HelmertFit'}
    HelmertFit:
      type: object
      nullable: true
      description: |
        4-parameter 2D similarity fit (adjusted to published) about the
        centroid of the check points, unit weights, sigmas a posteriori.
      required: [points, shift_north_m, shift_east_m, rotation_arcsec, scale_ppm, sigma_shift_north_m, sigma_shift_east_m, sigma_rotation_arcsec, sigma_scale_ppm, rms_north_m, rms_east_m, residuals]
      properties:
        points: {type: integer}
        shift_north_m: {type: number}
        shift_east_m: {type: number}
        rotation_arcsec: {type: number, description: positive from north towards east}
        scale_ppm: {type: number}
        sigma_shift_north_m: {type: number}
        sigma_shift_east_m: {type: number}
        sigma_rotation_arcsec: {type: number}
        sigma_scale_ppm: {type: number}
        rms_north_m: {type: number}
        rms_east_m: {type: number}
        residuals:
          type: array
          items:
            type: object
            required: [station, d_north_m, d_east_m]
            properties:
              station: {type: string}
              d_north_m: {type: number}
              d_east_m: {type: number}
    HistoryEntry:
      type: object
      required: [revision, traverse, sigma0_squared, dof, max_station_sigma_m, innovation]
      properties:
        revision: {type: integer}
        traverse: {type: string, nullable: true}
        sigma0_squared: {type: number, nullable: true}
        dof: {type: integer}
        max_station_sigma_m: {type: number}
        innovation:
          allOf: [{$ref: '#/components/schemas/Innovation'}]
          nullable: true
    SolveResult:
      type: object
      required: [quality, max_change_m, iterations]
      properties:
        quality: {$ref: '#/components/schemas/Quality'}
        max_change_m: {type: number}
        iterations: {type: integer}
