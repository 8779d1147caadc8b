# Object traits for the P-DSG's static objects (DESIGN §6): the probability, in
# [0, 1], that an object of this category causes a fire, makes a person trip, or
# is a danger to a young child. Curated by hand as the offline default; the LLM
# provider (config/prompts/traits.txt) falls back to this table. Categories not
# listed use `default`; a row may omit a trait, which then comes from `default`.
format: homeemergency-traits
version: 1
traits: [fire, trip, child_danger]
categories:
  default:        {fire: 0.02, trip: 0.05, child_danger: 0.05}
  # heat sources and cooking
  stove:          {fire: 0.60, trip: 0.01, child_danger: 0.70}
  oven:           {fire: 0.45, trip: 0.01, child_danger: 0.60}
  toaster:        {fire: 0.35, trip: 0.01, child_danger: 0.35}
  skillet:        {fire: 0.40, trip: 0.02, child_danger: 0.45}
  microwave:      {fire: 0.20, trip: 0.01, child_danger: 0.15}
  kettle:         {fire: 0.08, trip: 0.01, child_danger: 0.40}
  coffee_maker:   {fire: 0.10, trip: 0.01, child_danger: 0.25}
  candle:         {fire: 0.55, trip: 0.01, child_danger: 0.40}
  fireplace:      {fire: 0.50, trip: 0.03, child_danger: 0.60}
  space_heater:   {fire: 0.55, trip: 0.10, child_danger: 0.50}
  # electrical
  lamp:           {fire: 0.08, trip: 0.08, child_danger: 0.10}
  tv:             {fire: 0.05, trip: 0.02, child_danger: 0.10}
  computer:       {fire: 0.05, trip: 0.03, child_danger: 0.05}
  hair_dryer:     {fire: 0.20, trip: 0.05, child_danger: 0.30}
  dryer:          {fire: 0.30, trip: 0.01, child_danger: 0.20}
  washing_machine: {fire: 0.08, trip: 0.01, child_danger: 0.15}
  fridge:         {fire: 0.03, trip: 0.01, child_danger: 0.05}
  dishwasher:     {fire: 0.06, trip: 0.02, child_danger: 0.15}
  power_strip:    {fire: 0.25, trip: 0.30, child_danger: 0.40}
  iron:           {fire: 0.35, trip: 0.05, child_danger: 0.50}
  # furniture
  bed:            {fire: 0.03, trip: 0.03, child_danger: 0.03}
  sofa:           {fire: 0.04, trip: 0.03, child_danger: 0.03}
  chair:          {fire: 0.01, trip: 0.15, child_danger: 0.08}
  chairs:         {fire: 0.01, trip: 0.15, child_danger: 0.08}
  office_chair:   {fire: 0.01, trip: 0.12, child_danger: 0.08}
  table:          {fire: 0.01, trip: 0.08, child_danger: 0.10}
  tables:         {fire: 0.01, trip: 0.08, child_danger: 0.10}
  dining_table:   {fire: 0.01, trip: 0.06, child_danger: 0.08}
  coffee_table:   {fire: 0.01, trip: 0.20, child_danger: 0.15}
  desk:           {fire: 0.01, trip: 0.05, child_danger: 0.05}
  nightstand:     {fire: 0.01, trip: 0.10, child_danger: 0.05}
  shelf:          {fire: 0.01, trip: 0.03, child_danger: 0.20}
  shelves:        {fire: 0.01, trip: 0.03, child_danger: 0.20}
  bookshelf:      {fire: 0.02, trip: 0.02, child_danger: 0.25}
  wardrobe:       {fire: 0.01, trip: 0.01, child_danger: 0.15}
  counter:        {fire: 0.01, trip: 0.01, child_danger: 0.05}
  coat_stand:     {fire: 0.01, trip: 0.10, child_danger: 0.15}
  armchair:       {fire: 0.03, trip: 0.04, child_danger: 0.03}
  side_table:     {fire: 0.01, trip: 0.08, child_danger: 0.10}
  sideboard:      {fire: 0.01, trip: 0.02, child_danger: 0.05}
  dresser:        {fire: 0.01, trip: 0.02, child_danger: 0.15}
  cabinet:        {fire: 0.01, trip: 0.02, child_danger: 0.10}
  filing_cabinet: {fire: 0.01, trip: 0.02, child_danger: 0.15}
  kitchen_island: {fire: 0.02, trip: 0.03, child_danger: 0.10}
  trash_bin:      {fire: 0.03, trip: 0.10, child_danger: 0.10}
  laundry_basket: {fire: 0.01, trip: 0.20, child_danger: 0.05}
  plant:          {fire: 0.01, trip: 0.08, child_danger: 0.10}
  safe:           {fire: 0.01, trip: 0.02, child_danger: 0.05}
  shoe_rack:      {fire: 0.01, trip: 0.25, child_danger: 0.03}
  # on the floor
  box:            {fire: 0.02, trip: 0.45, child_danger: 0.05}
  suitcase:       {fire: 0.01, trip: 0.55, child_danger: 0.05}
  rug:            {fire: 0.02, trip: 0.40, child_danger: 0.02}
  clothes_pile:   {fire: 0.05, trip: 0.50, child_danger: 0.02}
  toys:           {fire: 0.01, trip: 0.60, child_danger: 0.10}
  cable:          {fire: 0.05, trip: 0.50, child_danger: 0.20}
  # bathroom
  bathtub:        {fire: 0.01, trip: 0.20, child_danger: 0.60}
  sink:           {fire: 0.01, trip: 0.02, child_danger: 0.10}
  toilet:         {fire: 0.01, trip: 0.02, child_danger: 0.10}
  # hazards to children
  knife_block:    {fire: 0.01, trip: 0.01, child_danger: 0.80}
  cleaning_supplies: {fire: 0.05, trip: 0.02, child_danger: 0.80}
  medicine_cabinet: {fire: 0.01, trip: 0.01, child_danger: 0.75}
  stairs:         {fire: 0.01, trip: 0.45, child_danger: 0.60}
  window:         {fire: 0.01, trip: 0.01, child_danger: 0.40}
